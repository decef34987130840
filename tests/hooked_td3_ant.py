"""td3_ant.py with the kill tests' hook: a run signals itself at a step or inside a write, never at a time.

TD3_ANT_TEST_SIGNAL=KILL@step:N sends this process SIGKILL as the training loop reaches step N;
KILL@write:N inside its N-th atomic write (the temp file complete, not yet renamed); a suffix #K waits for the
K-th check there (an evaluation at step N checks at each of its steps). TERM@, INT@ and STOP@ send those
signals instead. With TD3_ANT_TEST_SIGNAL_ONCE=<file>, only while that file is absent (it is created
when the signal is sent).
"""

import os
import signal
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import td3_ant  # noqa: E402

NAME, _, WHERE = os.environ.get("TD3_ANT_TEST_SIGNAL", "").partition("@")
WHERE, _, NTH = WHERE.partition("#")  # step:N#K: at the K-th check at step N
ONCE = os.environ.get("TD3_ANT_TEST_SIGNAL_ONCE", "")
writes, seen = 0, {}


def fire(where: str, pid: int | None = None) -> None:
    seen[where] = seen.get(where, 0) + 1
    if NAME and where == WHERE and seen[where] >= int(NTH or 1) and not (ONCE and os.path.exists(ONCE)):
        if ONCE:
            open(ONCE, "w").close()
        os.kill(pid or os.getpid(), getattr(signal, "SIG" + NAME))


def stop_if_asked(run, original=td3_ant.Run.stop_if_asked):
    fire(f"step:{run.t}")
    original(run)


def atomic_write(path, write, original=td3_ant.atomic_write):
    def counted(f):
        global writes
        write(f)
        f.flush()
        os.fsync(f.fileno())
        writes += 1
        fire(f"write:{writes}")

    original(path, counted)


td3_ant.Run.stop_if_asked = stop_if_asked
td3_ant.atomic_write = atomic_write

if __name__ == "__main__":
    sys.exit(td3_ant.main())
