"""Helpers shared by the test suite: emulator fixtures, a raw ARCOS client, sample records."""
