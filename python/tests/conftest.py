"""Fixtures: the repository's test data and the `matchfuse` command line
the API is checked against (MATCHFUSE_BIN, else target/release/matchfuse as
`cargo test --release` or `cargo build --release` leaves it)."""

import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data"


@pytest.fixture(scope="session")
def cli():
    exe = pathlib.Path(os.environ.get("MATCHFUSE_BIN", REPO / "target" / "release" / "matchfuse"))
    if not exe.is_file():
        pytest.fail(f"{exe}: no matchfuse binary to compare with (cargo build --release, or set MATCHFUSE_BIN)")

    def run(*args, cwd=None, check=True):
        env = dict(os.environ, MATCHFUSE_NO_PROGRESS="1")
        p = subprocess.run([str(exe), *map(str, args)], cwd=cwd, env=env, capture_output=True, text=True)
        if check and p.returncode != 0:
            raise AssertionError(f"matchfuse {' '.join(map(str, args))} exited {p.returncode}:\n{p.stderr}")
        return p

    return run


@pytest.fixture(scope="session")
def data():
    return DATA
