"""The shared CLI plumbing: exit codes, one-line errors, atomic writes, provenance, schema checks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import click
import pytest

from beakplanter import __version__, provenance
from beakplanter import cli as opts
from beakplanter.atomic import atomic_open, atomic_path
from beakplanter.errors import BeakplanterError, SchemaError
from tests.helpers import invoke


@opts.group("demo")
def demo():
    """A demo stage."""


@demo.command()
@opts.common
@opts.out_opt()
@opts.seed_opt
@click.option("--fail-after", type=int, default=None)
@click.option("--count", type=click.IntRange(1, 10), default=3)
def write(out, seed, fail_after, count):
    """Write COUNT lines, optionally failing midway."""
    with atomic_open(out) as fh:
        for i in range(count):
            if fail_after is not None and i == fail_after:
                raise BeakplanterError(f"{out}: failed at line {i}; try a smaller --count")
            fh.write(f"line {i} seed {seed}\n")
    opts.emit_summary(outputs=[out], metrics={"lines": count})


@demo.command()
@opts.common
def crash():
    raise RuntimeError("boom\nsecond line")


def test_success_writes_output_and_json(tmp_path):
    out = tmp_path / "a.txt"
    code, stdout, stderr = invoke(demo, "demo", ["write", "-o", str(out), "--seed", "7", "--json"])
    assert code == 0, stderr
    assert out.read_text().splitlines()[0] == "line 0 seed 7"
    summary = json.loads(stdout)
    assert summary == {"status": "ok", "outputs": [str(out)], "metrics": {"lines": 3}}


def test_bad_argument_is_usage_error_exit_2_one_line(tmp_path):
    code, stdout, stderr = invoke(demo, "demo", ["write", "-o", str(tmp_path / "a"), "--count", "99"])
    assert code == 2
    assert stderr.count("\n") == 1, stderr
    assert stderr.startswith("demo: usage error: ")
    assert "--count" in stderr
    assert not (tmp_path / "a").exists()


def test_unknown_command_is_usage_error():
    code, _, stderr = invoke(demo, "demo", ["nosuch"])
    assert code == 2 and stderr.count("\n") == 1


def test_failed_writer_leaves_no_output_and_no_temp(tmp_path):
    out = tmp_path / "b.txt"
    code, _, stderr = invoke(demo, "demo", ["write", "-o", str(out), "--fail-after", "2"])
    assert code == 1
    assert stderr == f"demo: error: {out}: failed at line 2; try a smaller --count\n"
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_failed_writer_keeps_previous_output(tmp_path):
    out = tmp_path / "c.txt"
    out.write_text("old\n")
    code, _, _ = invoke(demo, "demo", ["write", "-o", str(out), "--fail-after", "1"])
    assert code == 1
    assert out.read_text() == "old\n"


def test_unexpected_exception_is_one_line_without_traceback():
    code, _, stderr = invoke(demo, "demo", ["crash"])
    assert code == 1
    assert stderr.count("\n") == 1
    assert "Traceback" not in stderr and "RuntimeError: boom second line" in stderr


def test_traceback_only_with_vv():
    code, _, stderr = invoke(demo, "demo", ["crash", "-vv"])
    assert code == 1 and "Traceback" in stderr


def test_atomic_path_keeps_suffix_and_cleans_up(tmp_path):
    target = tmp_path / "x.h5"
    with pytest.raises(ValueError), atomic_path(target) as tmp:
        assert tmp.suffix == ".h5" and tmp.parent == tmp_path
        tmp.write_bytes(b"partial")
        raise ValueError("midway")
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_missing_folder_is_error(tmp_path):
    with pytest.raises(BeakplanterError, match="does not exist"), atomic_path(tmp_path / "no" / "x.csv"):
        pass


def test_provenance_records_hashes(tmp_path):
    f = tmp_path / "in.csv"
    f.write_bytes(b"abc")
    rec = provenance.make(tool="demo", seed=3, inputs=[f], argv=["demo", "x"])
    assert rec["version"] == __version__ and rec["seed"] == 3 and rec["argv"] == ["demo", "x"]
    assert rec["inputs"][0]["sha256"] == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"


@pytest.mark.parametrize(
    "found, ok",
    [("beakfit.fit/1", True), ("beakfit.fit/1.3", True), ("beakfit.fit/2", False), ("doe.model/1", False),
     (None, False), ("garbage", False)],
)
def test_check_schema(found, ok):
    if ok:
        provenance.check_schema(found, "beakfit.fit/1", "f.json")
    else:
        with pytest.raises(SchemaError) as info:
            provenance.check_schema(found, "beakfit.fit/1", "f.json")
        assert "f.json" in str(info.value)
        if found == "beakfit.fit/2":
            assert "beakfit.fit/2" in str(info.value) and "beakfit.fit/1" in str(info.value)


STAGES = ["beakfit", "planter-mesh", "dem-run", "doe", "optimize"]


def _script(name: str) -> str:
    return str(Path(sys.executable).parent / name)


@pytest.mark.parametrize("name", STAGES)
def test_console_scripts_help_and_version(name):
    if not os.path.exists(_script(name)):
        pytest.skip(f"{name} console script not installed in this interpreter's environment")
    version = subprocess.run([_script(name), "--version"], capture_output=True, text=True, timeout=120)
    assert version.returncode == 0 and version.stdout.strip() == f"{name} {__version__}"
    helped = subprocess.run([_script(name), "--help"], capture_output=True, text=True, timeout=120)
    assert helped.returncode == 0 and "Usage:" in helped.stdout


def test_sigpipe_is_quiet():
    if not os.path.exists(_script("doe")):
        pytest.skip("console scripts not installed")
    proc = subprocess.run(f"'{_script('doe')}' --help | head -c1 >/dev/null", shell=True, capture_output=True,
                          text=True, timeout=120)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr


def test_ruff_clean():
    ruff = Path(sys.executable).parent / "ruff"
    if not ruff.exists():
        pytest.skip("ruff not installed in this environment")
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([str(ruff), "check", str(root)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_bare_group_prints_full_help_exit_2():
    code, _, stderr = invoke(demo, "demo", [])
    assert code == 2
    assert "Usage:" in stderr and "Commands:" in stderr and stderr.count("\n") > 3


def test_atomic_output_honours_umask(tmp_path):
    target = tmp_path / "perm.txt"
    old = os.umask(0o022)
    try:
        with atomic_open(target) as fh:
            fh.write("x")
    finally:
        os.umask(old)
    assert (target.stat().st_mode & 0o777) == 0o644
