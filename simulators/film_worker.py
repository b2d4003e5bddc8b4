"""The simulated film's forward model in a child process.

The dried film's shape takes the forward model tens of seconds of numpy and compiled
kernels; in the dry run's own process it held the GIL against the protocol and could only
start once the film reached the lamp. In a child it runs on the other core from the moment
the exposure ends (the bitmap the LCD showed is all it needs; wash and drying do not
change it) while the protocol goes on. The parent pickles the film and the panel image to
a file, the child pickles the :class:`~pmt_lab.morph.MorphResult` back; progress lines
come over stderr. The child ends itself if its parent dies.

``python -P -m pmt_lab.simulators.film_worker JOB.pkl RESULT.pkl`` (started by
:func:`morph_in_child`; not a command for people). Used by the dry run; runtime code never
imports it.
"""

from __future__ import annotations

import asyncio
import logging
import os
import pickle
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)

#: Prefix of the child's progress lines on stderr (other lines are its log).
PROGRESS = "film-progress: "


def main(argv: list[str]) -> int:
    """Morph the pickled film and panel of ``argv[0]``; pickle the result to ``argv[1]``."""
    job, out = Path(argv[0]), Path(argv[1])
    parent = os.getppid()

    def progress(line: str) -> None:
        if os.getppid() != parent:  # the dry run is gone: nobody wants this film
            os._exit(1)
        sys.stderr.write(PROGRESS + line.replace("\n", " ") + "\n")
        sys.stderr.flush()

    film, panel = pickle.loads(job.read_bytes())
    result = film.morph(panel, progress)
    part = out.with_suffix(".part")
    part.write_bytes(pickle.dumps(result))
    os.replace(part, out)
    return 0


def job_bytes(film: Any, panel: Any) -> bytes:
    """The child's job file: the film (a :class:`~pmt_lab.simulators.film.DriedFilm`:
    specimen, printer profile, resolution) and the panel image, pickled."""
    return pickle.dumps((film, panel), protocol=5)


def model_inputs(film: Any, panel: Any) -> bytes:
    """Everything the film's shape depends on besides the code, as bytes: what
    :meth:`DriedFilm.morph` hands the forward model — the exposed pattern as the film saw
    it, the pixel pitch, the specimen's shrinkage ratios, thickness and seed, and the mesh
    resolution (not the specimen's caliper-noise state, which the model never reads, nor
    pickled objects, whose bytes may vary between processes)."""
    import numpy as np

    from pmt_lab.simulators.film import film_frame

    exposed = np.ascontiguousarray(film_frame(panel, film.profile))
    coupon = film.coupon
    numbers = (
        film.profile.pixel_pitch_x,
        coupon.shrinkage("irr"),
        coupon.shrinkage("non"),
        coupon.thickness,
        coupon.seed,
        film.resolution,
    )
    return repr((exposed.shape, numbers)).encode() + np.packbits(exposed).tobytes()


async def morph_in_child(job: bytes, notes: Callable[[str], None] | None) -> Any:
    """``film.morph(panel)`` of a job file (:func:`job_bytes`) in a child process; its
    progress lines go to ``notes``.

    Parameters
    ----------
    job
        The pickled film and panel.
    notes
        Told each progress line, on the event loop.

    Returns
    -------
    shape : MorphResult
        The dried film. Cancelling the task kills the child.
    """
    with tempfile.TemporaryDirectory(prefix="pmt-film-") as tmp:
        job_file, out = Path(tmp) / "job.pkl", Path(tmp) / "film.pkl"
        job_file.write_bytes(job)
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-P",
            "-m",
            "pmt_lab.simulators.film_worker",
            str(job_file),
            str(out),
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.DEVNULL,
            stderr=asyncio.subprocess.PIPE,
        )
        log: list[str] = []
        try:
            assert proc.stderr is not None
            async for raw in proc.stderr:
                line = raw.decode(errors="replace").rstrip("\n")
                if line.startswith(PROGRESS):
                    if notes is not None:
                        notes(line.removeprefix(PROGRESS))
                elif line:
                    log.append(line)
            code = await proc.wait()
        except BaseException:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
            raise
        if code != 0 or not out.exists():
            raise RuntimeError(f"the film's forward model failed ({code}): {' | '.join(log[-3:])}")
        return pickle.loads(out.read_bytes())


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
