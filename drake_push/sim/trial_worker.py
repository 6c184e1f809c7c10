"""A worker process that makes trial pushes for a :class:`TrialWorld`.

``python -m drake_push.sim.trial_worker READ_FD WRITE_FD``: builds its own
trial world from the first message and answers each job (one trial) with
its outcome, until told to stop or its input closes (the parent is gone).
A separate interpreter (not ``multiprocessing``): it never re-imports the
parent's ``__main__``, so any script or notebook can learn rules with it.

Messages are pickled frames (an 8-byte length, then the pickle; see
:func:`drake_push.sim.trials.send`):

* to the worker: ``("init", scenario, samples, seed, push_height, options)``,
  ``("job", run, index, pose, point, vector, sample)``, ``("stop",)``;
* from it: ``("ready",)``, ``("done", run, index, outcome)``,
  ``("error", text)``.
"""

from __future__ import annotations

import os
import sys
import traceback

from drake_push.sim.trials import TrialWorld, receive, send


def main(read_fd: int, write_fd: int) -> int:
    os.environ["DRAKE_PUSH_TRIAL_WORKERS"] = "0"  # a worker has none of its own
    world = None
    while True:
        message = receive(read_fd)
        if message is None or message[0] == "stop":
            return 0
        try:
            if message[0] == "init":
                _, scenario, samples, seed, push_height, options = message
                world = TrialWorld(scenario, samples, seed, push_height, workers=0, **options)
                send(write_fd, ("ready",))
            elif message[0] == "job":
                _, run, index, pose, point, vector, sample = message
                send(write_fd, ("done", run, index, world.push(pose, point, vector, sample)))
        except Exception:  # noqa: BLE001 - reported to the parent, which carries on alone
            send(write_fd, ("error", traceback.format_exc()))
            return 1


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]), int(sys.argv[2])))
