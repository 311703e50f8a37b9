"""Every python and sh block of docs/score.md runs as written, in order, after the README's quick
start (a shorter outputs/car here); a ``# file: NAME`` block is a file to write."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import imusim

DOCS = Path(__file__).resolve().parents[1] / "docs" / "score.md"


def _blocks():
    return re.findall(r"```(\w+)\n(.*?)```", DOCS.read_text(encoding="utf-8"), flags=re.S)


def test_the_blocks_of_docs_score_run_as_written(tmp_path):
    imusim.generate("car", tmp_path / "outputs" / "car", duration_s=60.0)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(sys.path),
        # The imusim command of this interpreter's environment first.
        "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]),
    }
    ran = []
    for lang, block in _blocks():
        first = block.splitlines()[0]
        if first.startswith("# file: "):
            (tmp_path / first.removeprefix("# file: ")).write_text(block, encoding="utf-8")
            ran.append(f"file {first}")
            continue
        if lang == "python":
            cmd = [sys.executable, "-c", block]
        elif lang == "sh":
            cmd = ["bash", "-euo", "pipefail", "-c", block]
        else:
            continue  # the synopsis (text) and YAML that is not a file to write
        res = subprocess.run(
            cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600,
            stdin=subprocess.DEVNULL,
        )  # fmt: skip
        assert res.returncode == 0, f"{first}\n{res.stdout}\n{res.stderr}"
        ran.append(first)
        last = res.stdout
    assert len(ran) == 5, ran  # filter and score; the CSV; its sidecar; score; the Python call
    # The last block prints the heading error's RMS of the CSV, made with 0.5 deg of noise.
    rms = float(last.strip().splitlines()[-1])
    assert abs(rms - math.radians(0.5)) < 0.1 * math.radians(0.5), rms
