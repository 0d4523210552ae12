"""A tuning process that does not stop after SIGTERM prints where it is (faulthandler), and one
that stops in time prints nothing extra."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

DUMP = "most recent call first"  # faulthandler's header for each thread's stack


def _run(body: str) -> subprocess.CompletedProcess[str]:
    code = textwrap.dedent(
        """
        import sys, time
        from pernn.tune.interrupts import Interrupts
        it = Interrupts(stuck_dump_s=0.3)
        """
    ) + textwrap.dedent(body)
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_a_process_held_up_after_sigterm_prints_its_stacks():
    res = _run(
        """
        with it.installed(), it.deferred():  # the signal is held back ...
            print("ready", flush=True)  # (handlers in place: the parent may signal)
            sys.stdin.readline()  # (wait until the parent has signalled)
            time.sleep(2.0)  # ... while a long step goes on
        """
    )
    assert res.returncode != 0  # the held-back signal is raised when the block ends
    assert "KeyboardInterrupt: signal 15" in res.stderr
    assert DUMP in res.stderr
    assert "<string>" in res.stderr.split(DUMP, 1)[1]  # the main thread's frame in the -c code


def test_a_process_that_stops_in_time_prints_no_stacks():
    res = _run(
        """
        with it.installed():
            try:
                print("ready", flush=True)
                sys.stdin.readline()
                time.sleep(5.0)
            except KeyboardInterrupt:
                pass
        time.sleep(1.0)  # alive past the dump time: leaving `installed` cancelled it
        print("done", flush=True)
        """
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "done"
    assert DUMP not in res.stderr
