"""td3_ant.py copied alone into an empty folder runs there: a tiny run, a SIGKILL after its first checkpoint,
and a resume that ends identical to the uninterrupted run. Nothing beside it is imported."""

import os
import re
import shutil
import signal
import subprocess
import sys

from conftest import SCRIPT, TINY, same_run, wait_for


def alone(folder, *args, **kw):
    """The copy in `folder`, in isolated mode (no PYTHONPATH, no user site), run from there."""
    return subprocess.Popen([sys.executable, "-I", os.path.join(folder, "td3_ant.py"), *TINY, *args], cwd=folder,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)  # fmt: skip


def test_td3_ant_copied_alone_trains_is_killed_and_resumes_bit_for_bit(tmp_path):
    folder = tmp_path / "alone"
    folder.mkdir()
    shutil.copy(SCRIPT, folder)
    whole = alone(folder, "--out", "whole")
    _, err = whole.communicate(timeout=300)
    assert whole.returncode == 0, err
    log = folder / "cut" / "results" / "TD3_AntBulletEnv-v0_0.log"
    cut = alone(folder, "--out", "cut")
    try:  # killed once its first checkpoint after step 0 is on disk: at a step, not at a time
        wait_for(lambda: log.exists() and "# checkpoint at step" in log.read_text(), "a checkpoint", 300)
        cut.send_signal(signal.SIGKILL)
        cut.communicate(timeout=60)
    finally:
        cut.kill()
    assert cut.returncode == -signal.SIGKILL
    resumed = alone(folder, "--out", "cut", "--resume")
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert re.search(r"^# resumed at step [1-9]\d* from ", log.read_text(), re.M)  # not from step 0
    assert sorted(os.listdir(folder)) == ["cut", "td3_ant.py", "whole"]  # it wrote nothing beside its runs
    assert same_run(str(folder / "cut"), str(folder / "whole"))
