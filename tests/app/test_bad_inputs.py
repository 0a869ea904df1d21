"""Bad inputs outside the CLI options: `palpate view` of a run whose executed.npz is
damaged says so in one line (the file, that it is damaged, how to get it back), exit
code 2, and writes no scene."""
from __future__ import annotations

import shutil
import zipfile

import numpy as np
import pytest

from palpation.app import cli
from palpation.app.viewer import RUN_DATA


def _cut(data: bytes) -> bytes:
    return data[: len(data) // 2]


def _flip_middle(data: bytes) -> bytes:
    b = bytearray(data)
    b[len(b) // 2] ^= 0xFF                     # inside a member's compressed bytes
    return bytes(b)


DAMAGE = {
    "empty": lambda data: b"",
    "first bytes only": lambda data: data[:10],
    "cut in half": _cut,
    "end record cut": lambda data: data[:-22],
    "a flipped byte": _flip_middle,
    "not a zip": lambda data: b"robot,ur5\n",
}


@pytest.fixture()
def run_copy(ur5_run, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(ur5_run.run_dir, d)
    (d / "scene.html").unlink()
    return d


def _view_fails(capsys, d) -> str:
    assert cli.main(["view", str(d)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert not (d / "scene.html").exists()              # nothing written
    return err[0]


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_view_of_a_damaged_executed_npz_is_one_line_naming_the_file_and_the_way_back(run_copy, capsys, damage):
    f = run_copy / "executed.npz"
    f.write_bytes(DAMAGE[damage](f.read_bytes()))
    line = _view_fails(capsys, run_copy)
    assert line.startswith(f"palpate view: error: {f} is damaged (")
    assert f"palpate run --config {run_copy / 'settings.toml'}" in line
    assert f"palpate replay {run_copy / 'log.mcap'} --render" in line


def test_view_of_an_npz_lacking_an_array_names_it(run_copy, capsys):
    f = run_copy / "executed.npz"
    with np.load(f) as z:
        kept = {k: z[k] for k in z.files if k != "tip"}
    np.savez_compressed(f, **kept)
    assert zipfile.is_zipfile(f) and "tip" in RUN_DATA
    line = _view_fails(capsys, run_copy)
    assert "damaged (no tip)" in line


def test_recovery_says_re_run_when_neither_settings_nor_log_survive(run_copy, capsys):
    f = run_copy / "executed.npz"
    f.write_bytes(f.read_bytes()[:100])
    (run_copy / "settings.toml").unlink()
    (run_copy / "log.mcap").unlink()
    assert _view_fails(capsys, run_copy).endswith("; re-run the session")


def test_view_of_the_intact_copy_still_renders(run_copy, capsys):
    assert cli.main(["view", str(run_copy)]) == 0
    assert (run_copy / "scene.html").stat().st_size > 1000
