"""A full disk: one line naming the file, the cause and what to do, the record saying the same, and a run
that resumes bit for bit once there is room."""

import json
import os
import shutil
import subprocess

import pytest

from conftest import PENDULUM, PENDULUM_NAME, run_cli, same_run

BIG = [*PENDULUM, "--hidden", "400", "300"]  # the paper's networks: a checkpoint of some MB


def mounted(folder, size: str):
    """A tmpfs of `size` at `folder`; the test skipped where mounting is refused."""
    folder.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.decode().strip() or 'mount failed'})")
    return folder


@pytest.fixture
def small_disk(tmp_path):
    """A 5 MB tmpfs: BIG's first checkpoint fits, its models at the next evaluation do not."""
    yield mounted(tmp_path / "small", "5M")
    subprocess.run(["umount", "-l", str(tmp_path / "small")], check=False)


@pytest.fixture
def tiny_disk(tmp_path):
    """A 1 MB tmpfs: BIG's models at step 0 do not fit, before its first checkpoint."""
    yield mounted(tmp_path / "tiny", "1M")
    subprocess.run(["umount", "-l", str(tmp_path / "tiny")], check=False)


@pytest.mark.slow
def test_a_full_disk_is_one_line_and_the_run_resumes_bit_for_bit_elsewhere(
    small_disk, tmp_path, pendulum_baseline
):
    out = str(small_disk / "run")
    r = run_cli(*BIG, "--out", out)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stderr  # no traceback
    assert lines[0].startswith(f"td3_ant.py: error: cannot write {out}/")
    assert ": no space left on device; free space there, then continue with: python td3_ant.py" in lines[0]
    with open(os.path.join(out, "results", PENDULUM_NAME + ".json")) as f:
        made = json.load(f)
    assert made["status"] == "failed" and made["reason"] == lines[0].removeprefix("td3_ant.py: error: ")
    roomy = str(tmp_path / "run")
    shutil.copytree(out, roomy)  # nothing was lost: the same folder, on a disk with room, goes on
    r = run_cli(*BIG, "--out", roomy, "--resume")
    assert r.returncode == 0, r.stderr
    assert run_cli(*BIG, "--out", str(tmp_path / "uninterrupted")).returncode == 0
    assert same_run(roomy, str(tmp_path / "uninterrupted"), PENDULUM_NAME)


def test_a_full_disk_before_the_first_checkpoint_says_to_start_again(tiny_disk):
    r = run_cli(*BIG, "--out", str(tiny_disk / "run"))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stderr
    assert lines[0].endswith(
        ": no space left on device; free space there, then start the run again (it has no checkpoint yet)"
    )
