"""map_server's PGM + YAML files: what we write reads back, a file written the way ROS's
map_saver writes it (bytes spelled out here, not by our writer) reads as it means, and a
broken file names itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from p2dx_maps.occupancy_file import read_occupancy, write_occupancy


def test_a_grid_written_reads_back_on_the_thresholds(tmp_path: Path) -> None:
    # rows from the lower edge: row 0 is y = origin
    cells = np.array([[-1, 0, 19, 20],
                      [50, 65, 66, 100]], dtype=np.int8)
    pgm, yaml = write_occupancy(tmp_path / "grid", cells, 100.0, (-1200.0, 300.0))
    data = pgm.read_bytes()
    assert data.startswith(b"P5\n4 2\n255\n")
    # the image's first row is the top edge (row 1 above): grey grey grey black black
    assert data[-8:] == bytes([205, 205, 0, 0, 205, 254, 254, 205])
    text = yaml.read_text()
    assert "image: grid.pgm" in text and "resolution: 0.1\n" in text
    assert "origin: [-1.2, 0.3, 0.0]" in text and "mode: trinary" in text
    back = read_occupancy(yaml)
    assert back.resolution_mm == pytest.approx(100.0)
    assert back.origin_mm == pytest.approx((-1200.0, 300.0))
    assert back.cells.tolist() == [[-1, 0, 0, -1], [-1, -1, 100, 100]]


def test_a_map_saver_file_with_a_comment_and_negate(tmp_path: Path) -> None:
    # what map_saver writes: a comment line in the header, 0 occupied, 254 free, 205 unknown
    (tmp_path / "m.pgm").write_bytes(b"P5\n# CREATOR: map_saver.cpp 0.050 m/pix\n3 2\n255\n"
                                     + bytes([0, 254, 205, 254, 254, 0]))
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.050000\n"
                                     "origin: [-10.000000, -5.000000, 0.000000]\nnegate: 0\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    m = read_occupancy(tmp_path / "m.yaml")
    assert m.cells.tolist() == [[0, 0, 100], [100, 0, -1]]  # bottom row first
    assert m.resolution_mm == pytest.approx(50.0) and m.origin_mm == (-10000.0, -5000.0)
    (tmp_path / "n.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
                                     "negate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    assert read_occupancy(tmp_path / "n.yaml").cells.tolist() == [[100, 100, 0], [0, 100, 100]]


def test_broken_files_name_themselves(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("image: a.pgm\norigin: [0, 0, 0]\n")
    with pytest.raises(ValueError, match=r"a\.yaml: no 'resolution'"):
        read_occupancy(tmp_path / "a.yaml")
    (tmp_path / "b.pgm").write_bytes(b"P2\n1 1\n255\n0\n")
    (tmp_path / "b.yaml").write_text("image: b.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(ValueError, match=r"b\.pgm: only binary 8-bit PGM"):
        read_occupancy(tmp_path / "b.yaml")
    (tmp_path / "c.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes(3))
    (tmp_path / "c.yaml").write_text("image: c.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(ValueError, match=r"c\.pgm: 3 pixels for a 4 x 4 image"):
        read_occupancy(tmp_path / "c.yaml")
    with pytest.raises(ValueError, match="rows and columns"):
        write_occupancy(tmp_path / "d", np.zeros(3, dtype=np.int8), 100.0, (0.0, 0.0))
