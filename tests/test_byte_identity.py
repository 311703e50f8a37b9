"""Shipped profiles: the same bytes on one machine, the same values within a tolerance on any.

What is reproducible, and how it is tested
------------------------------------------
* **One machine, one set of libraries: bit for bit.**  The same profile and seed give the same
  file bytes whether the run is made twice in one process, in a fresh process, or with any
  number of window workers (:func:`test_one_machine_gives_the_same_bytes`).
* **Another CPU: the same schema exactly, the same values within** :data:`RTOL`.  numpy picks
  its SIMD kernels for the transcendental functions (sin, cos, exp, log, arctan2...) by the CPU
  it runs on, and OpenBLAS picks its matrix kernels (``@``, ``inv``) likewise; kernels differ in
  the last bits.  The files' bytes then differ, so across machines the test compares values:
  ``data/shipped_reference.json`` holds, for every file of every shipped run, the digest of its
  schema (fields, types, units, the conventions metadata, row groups, codecs, encodings:
  compared exactly), its row count, a sample of rows (the first, the last and 24 drawn ones,
  every column) and every column's mean over all rows (so a change anywhere in a column shows).

The tolerance, derived and measured
-----------------------------------
A value is compared as ``|a - b| <= RTOL * S`` with ``S`` the scale its rounding errors are
relative to: the largest norm of its 3-vector over the file for the FRD/NED vector columns
(rotations mix their components, so a near-zero component carries the rounding of the whole
vector), pi for angles (lat, lon, roll, pitch, yaw, compared modulo 2 pi), the Earth radius for
heights (they go through ECEF, whose coordinates are ~6.4e6 m), 1 for the quaternion (compared
up to its sign, q and -q being the same attitude), the largest magnitude for the other columns.
Roll and yaw are ill-conditioned near pitch +-90 deg (only their sum or difference is defined
there; the ``calibration`` runs pass through it): their scale is divided by ``|cos(pitch)|``.

How last-bit differences propagate:

* The truth is closed forms evaluated per epoch, except position, which is a Chebyshev series
  per sub-piece of at most 5 s plus the cumulative sum of the sub-pieces' increments.  A kernel
  off by k ulps puts k eps (eps = 2.2e-16) of relative error on each velocity sample; the sum of
  up to 720 increments (the one-hour drive) adds at most 20 k eps of the distance travelled
  (< 0.02 rad of latitude), far below the k eps of the latitude itself.  No step integration
  amplifies anything: position, velocity, attitude and the ideal IMU stay within a few hundred
  eps of their scale.
* The Gauss-Markov biases (IMU, barometer) are recursions b_k = phi b_{k-1} + q w_k with
  phi = exp(-dt / tau).  phi off by k eps shifts b_k by up to k eps * (tau / dt) * max|b|: the
  recursion remembers tau / dt steps.  The largest tau / dt of the shipped runs is the
  aircraft's barometer, 900 s at 25 Hz = 22,500, so with k = 4 (the accuracy of numpy's SIMD
  kernels) the bound is 2.0e-11 of the bias scale.  RTOL = 1e-10 is that bound with a margin of
  5; on the physical scales it is 0.64 mm of position, 3e-10 rad of attitude, 1e-9 m/s^2 of
  specific force, far below anything the data are used for.

Measured on the machine of the record (AMD EPYC, numpy 2.4.6 with its X86_V3 kernels, OpenBLAS
0.3.31 Haswell kernels), largest ``|a - b| / S`` over all rows of all 29 files:

* numpy's baseline kernels (``NPY_DISABLE_CPU_FEATURES=X86_V3``) alone: bit-identical files;
* plus OpenBLAS's Nehalem kernels (``OPENBLAS_CORETYPE=Nehalem``): 5.8e-16 (2.6 eps); every
  file's bytes differ.  :func:`test_other_cpu_kernels_give_the_values_within_tolerance`;
* every transcendental result of numpy and ``math`` moved by a random -4..4 ulps (a stand-in for
  another CPU's kernels or another libm): 2.4e-12 (the barometer bias, as derived), 2.8e-13 for
  the IMU biases, 1.4e-13 for the rest.  :func:`test_math_off_by_ulps_stays_within_tolerance`;
  with -8..8 ulps the sampled values still pass at 1e-11.

Re-recording
------------
A deliberate change of the data (or of the imusim version, which the file metadata names) is
recorded with ``PYTHONPATH=. python tests/test_byte_identity.py record``, which regenerates the
runs and rewrites ``data/shipped_reference.json``; review its diff like code.

History: until this reference the test compared sha256 content digests recorded at commit
362622d on another machine; they held only on a CPU with that machine's kernels.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow
import pyarrow.parquet as pq
import pytest

# At collection, not inside a test: pytest rewrites (parses) imusim's modules on first import.
from imusim.pipeline import generate

ROOT = Path(__file__).resolve().parent
REFERENCE_PATH = ROOT / "data" / "shipped_reference.json"
TRAJECTORIES = ROOT.parent / "trajectories"

#: Relative tolerance of a value against its scale across CPUs (module docstring).
RTOL = 1e-10
#: WGS-84 semi-major axis [m]: the scale of heights, which pass through ECEF coordinates.
EARTH_RADIUS_M = 6378137.0
#: Rows drawn per file besides the first and the last.
DRAWN_ROWS = 24
#: How long a subprocess generating all the runs may take before it counts as hung [s].
HANG_GUARD_S = 600

#: The shipped runs: label, profile, IMU grade (None: the profile's), seed.  car.yaml carries an
#: automotive IMU ("car_automotive", as shipped); "ideal" gives the error-free car of the
#: original record.
RUNS = [
    ("car", "car", "ideal", 0),
    ("aircraft", "aircraft", None, 0),
    ("calibration", "calibration", None, 0),
    ("static", "static", None, 0),
    ("drive_1h", "drive_1h", None, 0),
    ("car_automotive", "car", None, 7),
    ("car_consumer", "car", "consumer", 7),
    ("calibration_consumer", "calibration", "consumer", 7),
    ("car_tactical", "car", "tactical", 7),
    ("calibration_tactical", "calibration", "tactical", 7),
]


def generate_runs(base: Path, labels=None, workers=None) -> Path:
    """Generate the shipped runs (all, or ``labels``) into ``base/<label>``, uncompressed.

    The plain writer settings (``compression="none"``) are those of the original record.
    """
    for label, name, grade, seed in RUNS:
        if labels is None or label in labels:
            generate(TRAJECTORIES / f"{name}.yaml", base / label, seed=seed, imu=grade,
                     compression="none", workers=workers)  # fmt: skip
    return base


# --- what a file is compared by ----------------------------------------------------------------


def schema_digest(f: pq.ParquetFile) -> str:
    """sha256 of the schema: fields with their metadata, file metadata, row groups' layout."""
    s, meta = f.schema_arrow, f.metadata
    desc = {
        "fields": [[fl.name, str(fl.type), fl.nullable, _text(fl.metadata)] for fl in s],
        "metadata": _text(s.metadata),
        "row_groups": [
            [meta.row_group(i).num_rows]
            + [
                [meta.row_group(i).column(j).compression,
                 sorted(meta.row_group(i).column(j).encodings)]
                for j in range(meta.num_columns)
            ]
            for i in range(meta.num_row_groups)
        ],
    }  # fmt: skip
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()


def _text(meta) -> dict:
    return {k.decode(): v.decode() for k, v in (meta or {}).items()}


def column_kinds(schema) -> dict[str, list]:
    """Each column's kind of comparison (module docstring) and, for vectors, its 3 columns."""
    names = schema.names
    kinds = {}
    for field in schema:
        c, meta = field.name, _text(field.metadata)
        stem, _, axis = c.rpartition("_")
        axes = ("x", "y", "z") if axis in ("x", "y", "z") else ("n", "e", "d")
        siblings = [f"{stem}_{a}" for a in axes]
        if str(field.type) == "bool":
            kinds[c] = ["exact", None]
        elif c in ("q_w", "q_x", "q_y", "q_z"):
            kinds[c] = ["quaternion", ["q_w", "q_x", "q_y", "q_z"]]
        elif c in ("roll", "yaw"):
            kinds[c] = ["euler", None]
        elif meta.get("unit") == "rad" and meta.get("frame") in ("WGS-84", "FRD->NED"):
            kinds[c] = ["angle", None]
        elif meta.get("unit") == "m" and meta.get("frame") == "WGS-84":
            kinds[c] = ["height", None]
        elif meta.get("frame") in ("FRD", "NED") and all(s in names for s in siblings):
            kinds[c] = ["vector", siblings]
        else:
            kinds[c] = ["scalar", None]
    return kinds


def _column(table, c) -> np.ndarray:
    col = table[c].combine_chunks()
    if str(col.type) == "bool":
        return col.to_numpy(zero_copy_only=False)
    return col.to_numpy(zero_copy_only=False).astype(np.float64)  # nulls -> NaN


def sample_file(path: Path) -> dict:
    """What the reference holds of one file (module docstring)."""
    with pq.ParquetFile(path) as f:
        digest, table = schema_digest(f), f.read()
    n = table.num_rows
    drawn = np.random.default_rng(n).choice(n, size=min(n, DRAWN_ROWS), replace=False)
    index = sorted({0, n - 1, *map(int, drawn)})
    kinds = column_kinds(table.schema)
    cols = {c: _column(table, c) for c in table.column_names}
    values, means, scales = {}, {}, {}
    for c, x in cols.items():
        kind, siblings = kinds[c]
        values[c] = [_json_value(v) for v in x[index]]
        if kind == "exact":
            means[c] = int(np.count_nonzero(x))
            continue
        if kind == "vector":
            norm = np.linalg.norm(np.stack([cols[s] for s in siblings]), axis=0)
            scales[c] = float(np.nanmax(norm))
        elif kind == "scalar":
            scales[c] = float(np.nanmax(np.abs(x))) if np.isfinite(x).any() else 0.0
        if kind != "euler":
            finite = x[np.isfinite(x)]
            vals = np.abs(finite) if kind == "quaternion" else finite
            means[c] = math.fsum(vals.tolist()) / max(len(vals), 1)
    return {"schema": digest, "columns": table.column_names, "rows": n, "index": index,
            "kind": kinds, "values": values, "mean": means, "scale": scales}  # fmt: skip


def _json_value(v):
    if isinstance(v, np.bool_):
        return bool(v)
    return None if np.isnan(v) else float(v)


def sample_runs(base: Path) -> dict:
    """The samples of every file of the runs under ``base``, keyed ``<label>/<file>``."""
    return {
        f"{label}/{p.name}": sample_file(p)
        for label, *_ in RUNS
        for p in sorted((base / label).glob("*.parquet"))
    }


def _scale(kind: str, c: str, ref: dict) -> float:
    if kind in ("angle", "euler"):
        return math.pi
    if kind == "height":
        return EARTH_RADIUS_M
    if kind == "quaternion":
        return 1.0
    return ref["scale"][c]


def compare(ref: dict, got: dict, rtol: float = RTOL) -> list[str]:
    """The differences of one file's sample ``got`` from its reference ``ref``, as messages."""
    problems = []
    for key in ("schema", "columns", "kind", "rows", "index"):
        if got[key] != ref[key]:
            problems.append(f"{key} differs: recorded {ref[key]!r:.200}, now {got[key]!r:.200}")
    if problems:
        return problems
    kinds = ref["kind"]
    val = {c: np.array([np.nan if v is None else v for v in ref["values"][c]]) for c in kinds}
    now = {c: np.array([np.nan if v is None else v for v in got["values"][c]]) for c in kinds}
    for c, (kind, siblings) in kinds.items():
        a, b = val[c], now[c]
        if kind == "exact" or not np.array_equal(np.isnan(a), np.isnan(b)):
            if ref["values"][c] != got["values"][c]:
                problems.append(f"{c}: values {got['values'][c]} != recorded {ref['values'][c]}")
            if kind == "exact" and got["mean"][c] != ref["mean"][c]:
                problems.append(f"{c}: {got['mean'][c]} true values != recorded {ref['mean'][c]}")
            continue
        scale = np.full(len(a), _scale(kind, c, ref))
        if kind == "quaternion":
            aligned = sum(val[s] * now[s] for s in siblings)
            b = np.where(aligned < 0, -b, b)
        d = np.abs(a - b)
        if kind in ("angle", "euler"):
            d = np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)
        if kind == "euler":
            with np.errstate(divide="ignore"):
                scale = scale / np.abs(np.cos(val["pitch"]))
        for i in np.nonzero(np.isfinite(a) & ~(d <= rtol * scale))[0][:3]:
            problems.append(
                f"{c} row {ref['index'][i]}: {float(b[i])!r} vs recorded {float(a[i])!r}, "
                f"off by {d[i]:.3g} > {rtol:g} * {scale[i]:.3g}"
            )
        if kind != "euler":
            dm = abs(got["mean"][c] - ref["mean"][c])
            if dm > rtol * _scale(kind, c, ref):
                problems.append(f"{c}: mean {got['mean'][c]!r} vs recorded {ref['mean'][c]!r}")
    return problems


def compare_runs(reference: dict, got: dict, rtol: float = RTOL) -> list[str]:
    """All differences of the samples ``got`` (:func:`sample_runs`) from ``reference``."""
    problems = []
    if sorted(got) != sorted(reference):
        problems.append(f"files differ: recorded {sorted(reference)}, now {sorted(got)}")
    for key in sorted(set(got) & set(reference)):
        problems += [f"{key}: {p}" for p in compare(reference[key], got[key], rtol)]
    return problems


# --- recording, and runs in another process ------------------------------------------------------


def write_reference(samples: dict, path: Path = REFERENCE_PATH) -> None:
    """Write ``samples`` as the reference, one line per file (diffs stay readable)."""
    features = _cpu_features()
    recorded_with = {
        "machine": f"{platform.machine()} {_cpu_model()}".strip(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numpy_simd": [f for f in _dispatch_targets() if features.get(f)],
        "pyarrow": pyarrow.__version__,
    }
    lines = [f" {json.dumps(k)}: {json.dumps(v, sort_keys=True)}" for k, v in samples.items()]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "{\n"
        f' "recorded_with": {json.dumps(recorded_with)},\n'
        ' "files": {\n' + ",\n".join(" " + line for line in lines) + "\n }\n}\n"
    )


def _cpu_model() -> str:
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""
    models = [ln.split(":", 1)[1].strip() for ln in info.splitlines() if "model name" in ln]
    return models[0] if models else ""


def _umath():
    """numpy's C core, which says what the CPU has and which SIMD targets numpy dispatches to."""
    try:
        from numpy._core import _multiarray_umath as umath  # numpy 2
    except ImportError:  # pragma: no cover - numpy 1
        from numpy.core import _multiarray_umath as umath
    return umath


def _cpu_features() -> dict:
    return dict(_umath().__cpu_features__)


def _dispatch_targets() -> list[str]:
    return list(_umath().__cpu_dispatch__)


_NUMPY_TRANSCENDENTAL = (
    "sin cos tan arcsin arccos arctan arctan2 sinh cosh tanh arcsinh arccosh arctanh "
    "exp exp2 expm1 log log2 log10 log1p power hypot cbrt"
)
_MATH_TRANSCENDENTAL = "sin cos tan asin acos atan atan2 sinh cosh tanh exp expm1 log log2 log10 "
_MATH_TRANSCENDENTAL += "log1p pow hypot cbrt"


def perturb_math(ulps: int, seed: int = 1) -> None:
    """Move every transcendental result of numpy and ``math`` by a random -ulps..ulps ulps.

    A stand-in for another CPU's kernels or another libm (all accurate to a few ulps).  Exact
    results (0, +-1) and non-finite ones are left alone: every implementation gets those
    right.  imusim looks ``np.sin`` and ``math.exp`` up at each call, so they see the
    replacements however early they were imported.
    """
    rng = np.random.default_rng(seed)

    def bump(y):
        if isinstance(y, np.ndarray) and y.dtype == np.float64:
            flat = y.reshape(-1)  # a view for the fresh (contiguous) results of a ufunc
            movable = np.isfinite(flat) & (np.abs(flat) > 1e-300) & (np.abs(flat) != 1.0)
            flat.view(np.int64)[movable] += rng.integers(-ulps, ulps + 1, int(movable.sum()))
            return y
        if isinstance(y, float) and math.isfinite(y) and 1e-300 < abs(y) != 1.0:
            box = np.array([y])
            box.view(np.int64)[0] += int(rng.integers(-ulps, ulps + 1))
            return type(y)(box[0])
        return y

    def wrapped(fn):
        def call(*args, **kwargs):
            return bump(fn(*args, **kwargs))

        return call

    for module, names in ((np, _NUMPY_TRANSCENDENTAL), (math, _MATH_TRANSCENDENTAL)):
        for name in names.split():
            if hasattr(module, name):
                setattr(module, name, wrapped(getattr(module, name)))


def _run_self(args: list[str], env_extra: dict[str, str]) -> subprocess.CompletedProcess:
    """Run this file as a script in a fresh interpreter with ``env_extra`` in its environment."""
    env = dict(os.environ, **env_extra)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT.parent), env.get("PYTHONPATH")]))
    proc = subprocess.run([sys.executable, __file__, *args], env=env, capture_output=True,
                          text=True, timeout=HANG_GUARD_S)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return proc


def main(argv: list[str]) -> None:
    """``record``; ``sample OUT.json [--perturb-ulps K]``; ``generate DIR WORKERS LABEL...``."""
    command, rest = argv[0], argv[1:]
    if command == "record":
        with tempfile.TemporaryDirectory() as d:
            write_reference(sample_runs(generate_runs(Path(d))))
    elif command == "sample":
        if rest[1:2] == ["--perturb-ulps"]:
            perturb_math(int(rest[2]))
        with tempfile.TemporaryDirectory() as d:
            samples = sample_runs(generate_runs(Path(d)))
        features = _cpu_features()
        Path(rest[0]).write_text(json.dumps({"features": features, "files": samples}))
    elif command == "generate":
        generate_runs(Path(rest[0]), labels=rest[2:], workers=int(rest[1]))
    else:
        raise SystemExit(f"unknown command {command!r}: record, sample or generate")


# --- the tests ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference() -> dict:
    return json.loads(REFERENCE_PATH.read_text())["files"]


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> Path:
    """All the shipped runs, generated in this process with the default workers."""
    return generate_runs(tmp_path_factory.mktemp("shipped"))


@pytest.mark.parametrize("label", [r[0] for r in RUNS])
def test_shipped_profiles_match_the_reference(generated, reference, label):
    """Schema exactly, values within RTOL of the reference recorded on another machine."""
    files = sorted((generated / label).glob("*.parquet"))
    got = {f"{label}/{p.name}": sample_file(p) for p in files}
    recorded = {k: v for k, v in reference.items() if k.split("/")[0] == label}
    problems = compare_runs(recorded, got)
    assert not problems, "\n".join(problems[:20])


#: Runs re-made for the byte comparisons: every sensor, IMU errors, a pass through pitch 90 deg.
BYTE_RUNS = ["car_consumer", "calibration_tactical", "aircraft"]


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_one_machine_gives_the_same_bytes(generated, tmp_path):
    """Same machine and libraries: the same bytes again in this process with one worker, and in
    a fresh process with three (every file, the manifest included)."""
    again = generate_runs(tmp_path / "again", labels=BYTE_RUNS, workers=1)
    _run_self(["generate", str(tmp_path / "fresh"), "3", *BYTE_RUNS], {})
    for label in BYTE_RUNS:
        first = _digests(generated / label)
        assert len(first) >= 3
        assert _digests(again / label) == first, label
        assert _digests(tmp_path / "fresh" / label) == first, label


def _other_kernels() -> dict[str, str]:
    """Environment that makes numpy and OpenBLAS use other kernels than this CPU's best.

    numpy: its dispatched SIMD targets that this CPU has are disabled (the baseline kernels
    remain); OpenBLAS: on x86-64 the Nehalem kernels (SSE4.2, no AVX or FMA), the oldest that
    numpy's x86-64 baseline still runs on.  Both are read at import, hence a fresh process.
    """
    features = _cpu_features()
    env = {"NPY_DISABLE_CPU_FEATURES": " ".join(f for f in _dispatch_targets() if features.get(f))}
    if platform.machine().lower() in ("x86_64", "amd64"):
        env["OPENBLAS_CORETYPE"] = "Nehalem"
    return env


def test_other_cpu_kernels_give_the_values_within_tolerance(reference, tmp_path):
    """Generated with the kernels of an older CPU: the values within RTOL of the reference.

    The bytes may differ there (on the machine of the record every file does, from OpenBLAS's
    kernels alone): only the schema and the values are compared, as across machines.
    """
    env = _other_kernels()
    _run_self(["sample", str(tmp_path / "samples.json")], env)
    result = json.loads((tmp_path / "samples.json").read_text())
    # The subprocess really ran without the disabled kernels.
    assert not any(result["features"].get(f) for f in env["NPY_DISABLE_CPU_FEATURES"].split())
    problems = compare_runs(reference, result["files"])
    assert not problems, "\n".join(problems[:20])


def test_math_off_by_ulps_stays_within_tolerance(reference, tmp_path):
    """Every transcendental result of numpy and math moved by -4..4 ulps (:func:`perturb_math`,
    a conservative stand-in for another CPU's kernels or libm): the values stay within RTOL."""
    _run_self(["sample", str(tmp_path / "samples.json"), "--perturb-ulps", "4"], {})
    result = json.loads((tmp_path / "samples.json").read_text())
    problems = compare_runs(reference, result["files"])
    assert not problems, "\n".join(problems[:20])


def test_the_comparison_sees_a_small_change(reference):
    """The tolerance is no blanket: a change of 100 RTOL of a value's scale is reported, in a
    sampled value and in a mean, and the schema digest is compared exactly."""
    key = "car_consumer/truth.parquet"
    ref = reference[key]
    for column, kind_scale in (("alt", EARTH_RADIUS_M), ("f_y", ref["scale"].get("f_y"))):
        changed = json.loads(json.dumps(ref))
        changed["values"][column][5] += 100 * RTOL * kind_scale
        assert any(column in p for p in compare(ref, changed)), column
        changed = json.loads(json.dumps(ref))
        changed["mean"][column] += 100 * RTOL * kind_scale
        assert any("mean" in p for p in compare(ref, changed)), column
    changed = dict(ref, schema="0" * 64)
    assert compare(ref, changed)
    assert compare(ref, ref) == []


if __name__ == "__main__":
    main(sys.argv[1:])
