"""A broken sensor plug-in (entry-point group ``imusim.sensors``) breaks nothing but itself.

Each test builds a tiny distribution in a temporary folder (a ``.dist-info`` folder with
``METADATA`` and ``entry_points.txt`` next to its module: importlib.metadata finds it on
``sys.path`` without pip) and runs real ``imusim`` commands in subprocesses with that folder on
PYTHONPATH.  The plug-in is reported once on stderr and skipped; the commands that do not need
it run; a profile that uses its key is refused with one paragraph naming the distribution and
the entry point.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DIST = "broken-sensor"
VERSION = "0.3"

#: kind -> (entry point name, module source, what the paragraph must say)
KINDS = {
    "raises": ("wheelspeed", "raise RuntimeError('no wheel here')\n", "RuntimeError: no wheel"),
    "no_plugin": ("wheelspeed", "SENSOR = 1\n", "PLUGIN is missing"),
    "not_a_plugin": ("wheelspeed", "PLUGIN = {'key': 'wheelspeed'}\n", "PLUGIN is dict"),
    "claims_gnss": (
        "gnss2",
        "from imusim.sensors.gnss import PLUGIN as _G\n"
        "import dataclasses\n"
        "PLUGIN = dataclasses.replace(_G, summary='a second gnss')\n",
        "claims the profile key 'gnss'",
    ),
}


def _distribution(root: Path, kind: str) -> Path:
    name, source, _ = KINDS[kind]
    site = root / kind
    info = site / f"broken_sensor-{VERSION}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {DIST}\nVersion: {VERSION}\n", encoding="utf-8"
    )
    (info / "entry_points.txt").write_text(
        f"[imusim.sensors]\n{name} = broken_sensor_{kind}\n", encoding="utf-8"
    )
    (site / f"broken_sensor_{kind}.py").write_text(source, encoding="utf-8")
    return site


def _imusim(site: Path, *args, stdin: str | None = None, cwd=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(site)])
    return subprocess.run(
        [sys.executable, "-m", "imusim", *map(str, args)],
        input=stdin,
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=300,
    )


def _names_the_plugin(text: str, kind: str) -> None:
    name, _, reason = KINDS[kind]
    assert f"{DIST} {VERSION}" in text, text
    assert f"'{name} = broken_sensor_{kind}'" in text and "imusim.sensors" in text, text
    assert reason in text, text
    assert "Traceback" not in text


@pytest.fixture(scope="module", params=list(KINDS))
def broken(request, tmp_path_factory):
    return request.param, _distribution(tmp_path_factory.mktemp("dist"), request.param)


def test_profiles_lists_the_builtin_ones_and_warns_once(broken):
    kind, site = broken
    r = _imusim(site, "profiles")
    assert r.returncode == 0, r.stderr
    assert "car" in r.stdout and "aircraft" in r.stdout
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: "), r.stderr
    _names_the_plugin(lines[0], kind)


def test_a_command_that_does_not_need_it_runs(broken, tmp_path):
    kind, site = broken
    out = tmp_path / "car"
    r = _imusim(site, "generate", "-p", "car", "--duration", "2", "-o", out, "--quiet")
    assert r.returncode == 0, r.stderr
    assert (out / "manifest.json").is_file() and (out / "gnss.parquet").is_file()
    r = _imusim(site, "verify", out, "--json")
    assert r.returncode == 0, r.stderr


PROFILE = textwrap.dedent(
    """\
    vehicle: car
    imu_rate_hz: 100
    initial: {lat_deg: 45, lon_deg: 7, alt_m: 300, heading_deg: 0, speed_mps: 0}
    segments: [{hold: {duration_s: 2}}]
    """
)


def test_a_profile_using_its_key_is_refused(broken, tmp_path):
    kind, site = broken
    name = KINDS[kind][0]
    out = tmp_path / "out"
    r = _imusim(site, "generate", "-p", "-", "-o", out, stdin=PROFILE + f"{name}: {{}}\n")
    assert r.returncode == 2, (r.stdout, r.stderr)
    errors = [line for line in r.stderr.splitlines() if not line.startswith("warning: ")]
    assert len(errors) == 1 and errors[0].startswith(f"error: <stdin>: {name}: "), r.stderr
    _names_the_plugin(errors[0], kind)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_a_working_plugin_still_registers(tmp_path):
    # The positive control: the same kind of distribution with a sound plug-in is a sensor.
    site = tmp_path / "ok"
    info = site / "good_sensor-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: good-sensor\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[imusim.sensors]\nbaro2 = good_sensor\n")
    (site / "good_sensor.py").write_text(
        "import dataclasses\nfrom imusim.sensors.baro import PLUGIN as _B, TABLE\n"
        "from imusim.core.contract import Table\n"
        "PLUGIN = dataclasses.replace(_B, key='baro2', tables=(Table('baro2', TABLE.columns),))\n"
    )
    code = "from imusim.sensors import plugins; print([p.key for p in plugins()])"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(site)]))
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert "'baro2'" in r.stdout
