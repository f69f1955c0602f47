"""The explorer over MPI: rank 0 serves the page, and every rank draws its box of each frame.

``mpirun -n N fieldscope explore FILE`` runs the web server on rank 0 alone (:mod:`fieldscope.app.server`).
Each frame its viewers ask for goes through :meth:`Frames.render`: rank 0 sends the scene to the other
ranks, and all of them render it together (:func:`fieldscope.distributed.run.render`: each its box,
composited up the tree to rank 0). The other ranks wait in :func:`serve`, one frame at a time, asleep
between frames (a blocking MPI receive would spin a core).

A frame the viewer no longer wants (the view changed, the page closed) is cancelled on every rank: rank 0's
cancel check, when it first answers yes, tells the others, whose own checks then answer yes too; the
collective check after a rank's render (:func:`~fieldscope.distributed.run.collective`) makes every rank
stop with :class:`~fieldscope.device.Cancelled` when any did, so none is left waiting in the composite.
Frames are rendered one at a time over the ranks (viewers on rank 0 take turns).
"""

from __future__ import annotations

import threading
import time

#: Message tags: a frame to render (or ``None``: stop), and the cancellation of frame ``job``.
JOB, CANCEL = 17, 18

#: Seconds a waiting rank sleeps between looks for its next frame.
POLL = 0.005


class Frames:
    """Rank 0's renderer for the explorer's viewers: every frame drawn by all ranks of ``comm``."""

    def __init__(self, comm):
        self.comm = comm
        self.lock = threading.Lock()
        self.job = 0

    def render(self, scene, field=None, device: str = "auto", first_frame: int = 0, cancel=None):
        """:func:`fieldscope.render` of ``scene`` over the ranks (``field``, the viewer's own copy, is not
        used: every rank reads the scene's data itself)."""
        from ..render.renderer import render

        with self.lock:
            self.job += 1
            job = self.job
            others = range(1, self.comm.size)
            for rank in others:
                self.comm.send((job, scene.to_json(indent=None), device, first_frame), dest=rank, tag=JOB)
            told = False

            def stop() -> bool:
                nonlocal told
                if cancel is None or not cancel():
                    return False
                if not told:
                    for rank in others:
                        self.comm.send(job, dest=rank, tag=CANCEL)
                    told = True
                return True

            return render(scene, device=device, first_frame=first_frame, cancel=stop, comm=self.comm)

    def close(self) -> None:
        """Let the other ranks' :func:`serve` return."""
        with self.lock:
            for rank in range(1, self.comm.size):
                self.comm.send(None, dest=rank, tag=JOB)


def serve(comm) -> None:
    """Ranks other than 0: render each frame rank 0 sends, until it sends ``None``."""
    from ..device import Cancelled
    from ..errors import FieldscopeError
    from ..render.renderer import render
    from ..scene import Scene

    while True:
        while not comm.Iprobe(source=0, tag=JOB):
            time.sleep(POLL)
        message = comm.recv(source=0, tag=JOB)
        if message is None:
            return
        job, text, device, first_frame = message
        cancelled = False

        def stop(job=job) -> bool:
            nonlocal cancelled
            while not cancelled and comm.Iprobe(source=0, tag=CANCEL):
                cancelled = comm.recv(source=0, tag=CANCEL) == job  # an earlier frame's arrives late: dropped
            return cancelled

        try:
            render(Scene.model_validate_json(text), device=device, first_frame=first_frame, cancel=stop, comm=comm)
        except (Cancelled, FieldscopeError):
            pass  # every rank stopped together; rank 0 tells the page
