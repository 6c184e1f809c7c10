"""A first ``drake-push run``'s one-time work, done beside it and said as it
happens.

A fresh install has two things to compile once: the pushing mechanics
(numba's JIT, kept in its cache) and the planner's kernels (numba's
ahead-of-time compiler, an extension module). Done in the run's own
process, one after the other, they held the first push back by most of a
minute. So :func:`start` hands them to a second process, which compiles the
mechanics first (the first push needs them: the learned controller's
forward table, the context controller's trials) and then builds the
planner's extension, which only the next runs need: this run plans with
numba's JIT instead (:func:`drake_push.planning.compiled.defer`), which
compiles the few kernels a plan calls in about half the time the whole
extension takes, at once, on the other core, while the mechanics compile.
The run then waits for the mechanics only where it needs them
(:func:`drake_push.onetime.need`).

Every step is said as it happens, on the run's progress lines::

    one-time: compiling the pushing mechanics, then the planner's kernels, in a second process (once per install, about 10-20 s and 20-30 s) ...
    one-time: compiling the planner's kernels for this run (numba's JIT) (about 5-15 s) ...
    one-time: compiling the planner's kernels for this run (numba's JIT): done in 7.9 s
    one-time: the pushing mechanics: compiled in 11.2 s (waited 3.1 s for them)
    one-time: building the learned controller's forward table for this part (...) ...
    ...
    one-time: the planner's kernels: compiled in 21.5 s, for the next runs

The second process prints one line per part it has finished, ``done NAME
SECONDS`` or ``failed NAME WHY`` (:func:`_main`); the run reads them as it waits. A
run that ends before the extension is built waits for it (said, with the
seconds so far); a run that is interrupted stops it with SIGINT, which
leaves no half-built file (the build renames a finished file into place).
A part the second process could not do is done by the run itself where it
is needed, as without this module.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections import deque
from pathlib import Path

from drake_push import onetime

#: What each part is called in the lines, and its rough cost (measured on
#: this project's 2-core machine: the low end idle, the high end beside
#: other work).
PARTS = {
    "mechanics": ("the pushing mechanics", "about 10-20 s"),
    "kernels": ("the planner's kernels", "about 20-30 s"),
}


def missing() -> list[str]:
    """The parts still to be compiled in this install, in the order the
    second process does them."""
    from drake_push.mechanics import compiled_on_disk
    from drake_push.planning import compiled

    parts = []
    if not compiled_on_disk():
        parts.append("mechanics")
    if compiled.missing():
        parts.append("kernels")
    return parts


class Helper:
    """The second process, and what it has said so far."""

    def __init__(self, parts: list[str]):
        self.parts = list(parts)
        self.finished: dict[str, str | None] = {}  # part: None if done, else why not
        self.took: dict[str, float] = {}
        self.said: set[str] = set()
        self._tail: deque[str] = deque(maxlen=5)
        # The child imports this very package (not another one in its
        # working folder), whatever put it on this process's sys.path.
        tree = str(Path(__file__).resolve().parent.parent)
        self.started = time.perf_counter()
        self.process = subprocess.Popen(
            [sys.executable, "-c", _CHILD, tree, *self.parts],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    def _read_until(self, part: str) -> None:
        """Reads the child's lines until it has finished ``part`` or ended."""
        while part not in self.finished:
            line = self.process.stdout.readline()
            if not line:  # ended without a word on it
                self.process.wait()
                tail = "; ".join(self._tail)
                for rest in self.parts:
                    self.finished.setdefault(
                        rest,
                        f"the second process ended (exit status {self.process.returncode})"
                        + (f": {tail}" if tail else ""),
                    )
                return
            line = line.rstrip("\n")
            words = line.split(" ", 2)
            if len(words) == 3 and words[0] == "done" and words[1] in self.parts:
                self.finished[words[1]] = None
                self.took[words[1]] = float(words[2])
            elif len(words) == 3 and words[0] == "failed" and words[1] in self.parts:
                self.finished[words[1]] = words[2]
            else:  # a warning or a traceback's line: kept for a failure
                self._tail.append(line.strip())

    def wait(self, part: str, *, after: str = "") -> bool:
        """Waits for ``part``, says how it went (once), and returns whether
        it was done (False: whoever needs it does it itself)."""
        if part not in self.parts:
            return False
        waited = 0.0
        if part not in self.finished:
            waiting = time.perf_counter()
            self._read_until(part)
            waited = time.perf_counter() - waiting
        why = self.finished[part]
        if part not in self.said:
            self.said.add(part)
            name = PARTS[part][0]
            if why is not None:
                onetime.say(f"{name}: not compiled in the second process ({why})")
            else:
                onetime.say(f"{name}: compiled in {self.took[part]:.1f} s" + (
                    after or f" (waited {waited:.1f} s for them)"))  # fmt: skip
        return why is None

    def finish(self) -> None:
        """At the end of the run: waits for what the child is still doing
        (the planner's extension, for the next runs), saying so first."""
        for part in self.parts:
            if part not in self.finished:
                onetime.say(f"waiting for the second process to finish {PARTS[part][0]} "
                            f"({time.perf_counter() - self.started:.0f} s so far) ...")  # fmt: skip
            self.wait(part, after=", for the next runs" if part == "kernels" else "")
        try:  # it has said its last line, and exits
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pass
        self.stop()

    def stop(self) -> None:
        """Ends the child if it is still running (an interrupted run): with
        SIGINT, so that a build removes its scratch folder."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self.process.stdout is not None:
            self.process.stdout.close()


    def forget(self) -> None:
        """Undoes what :func:`start` arranged for this process (a command
        run in-process, as the tests do, leaves nothing behind for the next
        one), except the JIT planner a process keeps once chosen."""
        from drake_push.planning import compiled

        onetime.expect("mechanics", None)
        compiled.defer(None)


def start() -> Helper | None:
    """Starts the second process if anything is missing, says so, and
    arranges for this process: the JIT planner while the extension is being
    built, and a wait for the mechanics where they are first needed.
    Returns None when there is nothing to do."""
    parts = missing()
    if not parts:
        return None
    from drake_push.planning import compiled

    names = ", then ".join(PARTS[p][0] for p in parts)
    costs = " and ".join(PARTS[p][1].removeprefix("about ") for p in parts)
    onetime.say(f"compiling {names}, in a second process (once per install, about {costs}) ...")
    helper = Helper(parts)
    if "mechanics" in parts:
        onetime.expect("mechanics", lambda: helper.wait("mechanics"))
    if "kernels" in parts:
        compiled.defer("the ahead-of-time extension is being built in a second process")
        # Now, while the second process compiles the mechanics: the run
        # builds its controller (which waits for them) before it plans.
        from drake_push.planning.planner import warm_up

        try:
            with onetime.step("compiling the planner's kernels for this run (numba's JIT)",
                              "about 5-15 s"):  # fmt: skip
                warm_up()
        except BaseException:  # Ctrl-C: the caller has no helper to stop yet
            helper.stop()
            helper.forget()
            raise
    return helper


#: The second process's start: this package's folder first on sys.path
#: unless ``drake_push`` is found there already (a regular install's
#: site-packages is not put before the standard library), then :func:`_main`.
_CHILD = """
import importlib.util, os, sys
tree = sys.argv[1]
spec = importlib.util.find_spec("drake_push")
found = spec and spec.origin and os.path.realpath(os.path.dirname(os.path.dirname(spec.origin)))
if found != os.path.realpath(tree):
    sys.path.insert(0, tree)
from drake_push.firstrun import _main
sys.exit(_main(sys.argv[2:]))
"""


def _main(parts: list[str]) -> int:
    """The second process: each part in turn, one line when it is done."""
    for part in parts:
        started = time.perf_counter()
        try:
            if part == "mechanics":
                from drake_push.mechanics import push

                push.compile_now()
            elif part == "kernels":
                from drake_push.planning import compiled

                backend = compiled.backend()
                if backend.module is None:
                    raise RuntimeError(backend.reason)
            else:
                raise ValueError(f"no such part {part!r} (known: {', '.join(PARTS)})")
        except KeyboardInterrupt:
            return 130
        except Exception as error:
            why = str(error).splitlines()[0] if str(error) else repr(error)
            print(f"failed {part} {why}", flush=True)
            continue
        print(f"done {part} {time.perf_counter() - started:.1f}", flush=True)
    return 0


if __name__ == "__main__":  # python -m drake_push.firstrun mechanics kernels
    sys.exit(_main(sys.argv[1:]))
