"""Shared fixtures: the CLI binary the results are compared with, and the recordings."""

import json
import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
WALK = REPO / "data" / "HDM_mm_01-02_03_120.c3d"
SHARED = pathlib.Path(os.environ.get("MOCAP_FIXTURES", REPO.parent / "shared" / "data" / "mocap"))


@pytest.fixture(scope="session")
def cli():
    """Runs `mocap-retarget ARGS...`; returns the CompletedProcess (text, not checked)."""
    # Where cargo put it: CARGO_TARGET_DIR when set (as in .ci/run's shared build), else target/.
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    exe = pathlib.Path(os.environ.get("MOCAP_RETARGET_BIN", target / "release" / "mocap-retarget"))
    assert exe.is_file(), f"{exe} not found: run `cargo build --release` first (or set MOCAP_RETARGET_BIN)"

    def run(*args, check=True):
        p = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=600)
        if check:
            assert p.returncode == 0, f"mocap-retarget {' '.join(map(str, args))} failed:\n{p.stderr}"
        return p

    return run


def cli_error(proc):
    """The message of the CLI's last `error: ...` line."""
    assert proc.returncode != 0, "the CLI was expected to fail"
    lines = [l for l in proc.stderr.splitlines() if l.startswith("error: ")]
    assert lines, proc.stderr
    return lines[-1][len("error: "):]


def cli_json(proc):
    return json.loads(proc.stdout)


@pytest.fixture(scope="session")
def walk():
    assert WALK.is_file(), WALK
    return WALK


@pytest.fixture(scope="session")
def shared():
    assert SHARED.is_dir(), f"{SHARED}: run scripts/fetch-fixtures, or set MOCAP_FIXTURES to the recordings' folder"
    return SHARED
