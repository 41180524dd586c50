"""The commands' shared skeleton (gsmpc.command): exit codes, the stop signals, the error line."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from gsmpc import command
from gsmpc.command import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, StopOnSignals, exit_for_signal
from gsmpc.study.loop import StopToken

PKG = Path(command.__file__).resolve().parent


def test_exit_codes():
    assert (EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT) == (0, 1, 2)
    assert exit_for_signal(signal.SIGINT) == 130 and exit_for_signal(signal.SIGTERM) == 143
    assert [s.name for s in command.stop_signals()] == ["SIGINT", "SIGTERM", "SIGHUP"]


class Stream:
    """A stand-in for sys.stderr that records what is written and whether it was flushed after."""

    def __init__(self):
        self.text, self.flushed = "", False

    def write(self, s):
        self.text += s
        self.flushed = False
        return len(s)

    def flush(self):
        self.flushed = True


def test_error_line(monkeypatch):
    err = Stream()
    monkeypatch.setattr(sys, "stderr", err)
    assert command.error("gsmpc.x", "bad --y: valid: a, b") == EXIT_BAD_INPUT
    assert err.flushed  # a line that must be seen before the process ends
    assert command.error("gsmpc.x", "disk full", EXIT_FAILED) == EXIT_FAILED
    assert err.text.splitlines() == ["gsmpc.x: error: bad --y: valid: a, b", "gsmpc.x: error: disk full"]
    assert err.flushed


def test_the_stop_message_goes_to_stderr_flushed_by_default(monkeypatch):
    err = Stream()
    monkeypatch.setattr(sys, "stderr", err)
    with StopOnSignals(StopToken(), "gsmpc.x", "stopping and writing") as s:
        os.kill(os.getpid(), signal.SIGTERM)
    assert err.text == "\ngsmpc.x: SIGTERM: stopping and writing\n" and err.flushed
    assert s.code() == 143


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_sets_the_stop_once_and_gives_its_exit_code(sig):
    said: list[str] = []
    stop = StopToken()
    before = signal.getsignal(sig)
    reached = []
    with StopOnSignals(stop, "gsmpc.x", "stopping", say=said.append) as s:
        assert s.code(EXIT_FAILED) == EXIT_FAILED and not stop.is_set()
        os.kill(os.getpid(), sig)
        os.kill(os.getpid(), signal.SIGINT)  # a second one: one more request to stop, ignored
        reached.append("after")  # by default the second one does not interrupt the block
    assert reached == ["after"]
    assert stop.is_set() and stop.reason == sig.name
    assert said == [f"\ngsmpc.x: {sig.name}: stopping"]
    assert s.code(EXIT_FAILED) == 128 + sig and s.code(stopped=True) == 128 + sig
    assert signal.getsignal(sig) is before  # the old handler is back


def test_stopped_without_a_signal_is_sigint_and_nothing_is_the_default():
    with StopOnSignals(StopToken(), "gsmpc.x", "stopping", say=lambda t: None) as s:
        pass
    assert s.code() == EXIT_OK and s.code(EXIT_FAILED) == EXIT_FAILED
    assert s.code(stopped=True) == 130


def test_a_second_signal_can_stop_the_waiting():
    said: list[str] = []
    stop = StopToken()
    reached = []
    with StopOnSignals(stop, "gsmpc.x", "stopping", say=said.append, second_interrupts=True) as s:
        os.kill(os.getpid(), signal.SIGTERM)
        reached.append("first")
        os.kill(os.getpid(), signal.SIGINT)  # raises KeyboardInterrupt here; the block ends
        reached.append("second")
    assert reached == ["first"] and len(said) == 1
    assert s.code() == 128 + signal.SIGTERM  # the command ends as stopped by the first


def test_keyboard_interrupt_without_a_signal_is_not_swallowed():
    with pytest.raises(KeyboardInterrupt):
        with StopOnSignals(StopToken(), "gsmpc.x", "stopping", say=lambda t: None, second_interrupts=True):
            raise KeyboardInterrupt


def test_start_up_handler_raises_system_exit_with_the_signal(monkeypatch):
    err = Stream()
    monkeypatch.setattr(sys, "stderr", err)
    before = {s: signal.getsignal(s) for s in command.stop_signals()}
    try:
        command.exit_on_stop_signals("gsmpc.x")
        for sig in command.stop_signals():
            with pytest.raises(SystemExit) as e:
                os.kill(os.getpid(), sig)
            assert e.value.code == 128 + sig
            assert err.text.endswith(f"\ngsmpc.x: {sig.name}: stopped\n") and err.flushed
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def test_start_up_handler_exits_with_the_signal_and_one_line():
    code = ("import os, signal, time\n"
            "from gsmpc.command import exit_on_stop_signals\n"
            "exit_on_stop_signals('gsmpc.x')\n"
            "os.kill(os.getpid(), signal.SIGHUP)\n"
            "time.sleep(5)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert run.returncode == 128 + signal.SIGHUP
    assert run.stderr.strip() == "gsmpc.x: SIGHUP: stopped"


def test_only_the_skeleton_and_the_pool_install_signal_handlers():
    """One skeleton: no command module sets its own handlers or spells its own exit codes."""
    allowed = {PKG / "command.py", PKG / "study" / "pool.py"}
    handlers = [str(f.relative_to(PKG)) for f in sorted(PKG.rglob("*.py"))
                if f not in allowed and "signal.signal(" in f.read_text(encoding="utf-8")]
    assert handlers == []
    spelled = [str(f.relative_to(PKG)) for f in sorted(PKG.rglob("*.py"))
               if f != PKG / "command.py" and "return 128 +" in f.read_text(encoding="utf-8")]
    assert spelled == []
