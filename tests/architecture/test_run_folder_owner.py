"""The run folder has one owner: only fusion_runtime/report/run_folder.py writes metrics.json
(every other writer calls its write_metrics)."""

from __future__ import annotations

import re

from tests.support.imports import ROOT, project_modules


def test_only_the_run_folder_module_writes_metrics_json() -> None:
    writers = []
    for name, path in project_modules().items():
        text = path.read_text(encoding="utf-8")
        if re.search(r"metrics\.json\"\)\s*\.write_(text|bytes)", text) or re.search(
                r"open\([^)]*metrics\.json[^)]*[\"']w", text):
            writers.append(name)
    assert writers == [], f"metrics.json written outside run_folder.write_metrics: {writers}"
    owner = (ROOT / "fusion_runtime/report/run_folder.py").read_text(encoding="utf-8")
    assert 'run_dir / "metrics.json"' in owner
