"""The loop an experiment run shares (the impact's ImpactRun, the collision's CollisionRun).

Chunks of ``config.sample_every`` steps; after each: a sample, the energy ledger every
``config.ledger_every`` steps, a frame every ``config.frame_every`` [s] (or when the
experiment asks for one), the progress callback, and the run file rewritten at the
checkpoint cadence (``checkpoint_every_steps``, ``checkpoint_every_wall`` [s]).  At the
end: the last ledger sample, the last frame and the finished file.
"""

from __future__ import annotations

import time
from pathlib import Path

from .io import Checkpoint, write_run
from .material import Material
from .progress import ProgressBar
from .state import State



def check_output(out: str | Path, overwrite: bool, to_overwrite: str, to_continue: str) -> Path:
    """The run file to write, refused when it exists (unless ``overwrite``) or its directory
    does not; the message says how to overwrite it (``to_overwrite``) or continue it
    (``to_continue``) instead."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"run file {out} exists; overwrite it ({to_overwrite}) or continue it ({to_continue})")
    if not out.parent.exists():
        raise FileNotFoundError(f"output directory '{out.parent}' does not exist")
    return out

class RunLoop:
    """Base of an experiment run.  A subclass holds ``sim``, ``config``, ``result`` (with
    ``wall_s``, ``cpu_s`` [s]), ``frame_times``, ``frames_pending``, ``frames_written``,
    ``next_frame_t`` [s], ``out``, ``overwrite``, and defines :meth:`started`, :meth:`start`,
    ``_sample``, ``_sample_ledger``, ``_done`` (the end reason or None) and ``record``."""

    @property
    def state(self) -> State:
        return self.sim.state

    # -- hooks of the subclasses ---------------------------------------------------------
    def started(self) -> bool:
        """Whether :meth:`start` has recorded the initial samples."""
        raise NotImplementedError

    def start(self) -> None:
        """Record the initial samples and frame."""
        raise NotImplementedError

    def _after_sample(self) -> None:
        """Called after each sample (the impact checks its stop criteria here)."""

    def _extra_frame_due(self) -> bool:
        """A frame the experiment wants now besides the regular ones."""
        return False

    def _finish(self, reason: str) -> None:
        """Called with the end reason before the last write."""

    # -- the loop --------------------------------------------------------------------------
    def _frame(self) -> None:
        self.frames_pending.append(self.state.copy())
        self.frame_times.append(self.state.time)

    def run(self, progress=None, checkpoints: bool = True, kill_after_steps: int | None = None) -> dict:
        """Run to the end rule; ``progress(run)`` is called after each chunk.

        checkpoints : rewrite the run file at the configured cadence (else only at the end)
        kill_after_steps : for tests, stop (as if killed) after writing the
            checkpoint that follows this many steps.
        """
        cfg, sim = self.config, self.sim
        if not self.started():
            self.start()
        t_wall0, t_cpu0 = time.perf_counter(), time.process_time()
        wall_ck = time.perf_counter()
        steps_since_ck = 0
        wall_before, cpu_before = self.result["wall_s"], self.result["cpu_s"]
        while True:
            reason = self._done()
            if reason is not None:
                break
            n = cfg.sample_every
            sim.run(n)
            steps_since_ck += n
            self._sample()
            self._after_sample()
            if sim.state.step % cfg.ledger_every < n:
                self._sample_ledger()
            if sim.state.time >= self.next_frame_t - 0.5 * sim.dt:
                self._frame()
                self.next_frame_t += cfg.frame_every
            elif self._extra_frame_due():
                self._frame()
            self.result["wall_s"] = wall_before + time.perf_counter() - t_wall0
            self.result["cpu_s"] = cpu_before + time.process_time() - t_cpu0
            if progress is not None:
                progress(self)
            if checkpoints and (steps_since_ck >= cfg.checkpoint_every_steps or
                                time.perf_counter() - wall_ck >= cfg.checkpoint_every_wall):
                self.write(final=False)
                steps_since_ck = 0
                wall_ck = time.perf_counter()
                if kill_after_steps is not None and sim.state.step >= kill_after_steps:
                    return self.result
        res = self.result
        res["t_end"], res["end_reason"], res["steps"] = self.state.time, reason, self.state.step
        self._finish(reason)
        res["wall_s"] = wall_before + time.perf_counter() - t_wall0
        res["cpu_s"] = cpu_before + time.process_time() - t_cpu0
        self._sample_ledger()
        if not self.frame_times or self.frame_times[-1] != self.state.time:
            self._frame()
        self.write(final=True)
        return res

    def write(self, final: bool) -> None:
        """Write the whole run file atomically (frames so far, series, checkpoint)."""
        write_run(self.out, self.record(final), self.frames_pending, overwrite=self.overwrite)
        self.frames_written += len(self.frames_pending)
        self.frames_pending = []

    def checkpoint(self, **extra) -> Checkpoint:
        """The engine's state between two steps, with the experiment's ``extra`` fields."""
        sim, nl = self.sim, self.sim.nlist
        return Checkpoint(state=self.state, F=sim.F, T=sim.T, D=sim.D, held=sim.held(), work=sim.work,
                          x_ref=nl.x_ref, half_skin=nl.half_skin,
                          x_large_build=nl.x_large_build if nl.x_large_build is not None else nl.x_ref,
                          builds=nl.stats.builds, large_builds=nl.stats.large_builds,
                          d_small_at_large_build=sim.d_small_at_large_build, e0=sim.e0,
                          next_frame_t=self.next_frame_t, **extra)


class Experiment:
    """Base of the user-level experiments (``Impact``, ``AggregateCollision``): a
    :class:`RunLoop` run as ``_run``, run with or without a progress bar; ``BAR`` is the
    bar's name and ``_status(run)`` its status line, ``_summary(run)`` the summary lines."""

    BAR = "run"

    @staticmethod
    def _status(run) -> str:
        return ""

    @staticmethod
    def _summary(run) -> list:
        return []

    def run(self, progress=False, checkpoints: bool = True) -> dict:
        """Run to the end; returns the run's result.

        progress : True for a progress bar on stderr, or a callable ``f(run)`` after each chunk
        checkpoints : rewrite the run file at the configured cadence (False: only at the end)
        """
        bar = ProgressBar(self.config.t_max, self.BAR, self._status) if progress is True else None
        try:
            return self._run.run(progress=bar or (progress or None), checkpoints=checkpoints)
        finally:
            if bar is not None:
                bar.close()

    def summary(self) -> str:
        return "\n".join(self._summary(self._run))

    @property
    def out(self) -> Path:
        """The run file."""
        return self._run.out

    @property
    def config(self):
        return self._run.config

    @property
    def material(self) -> Material:
        return self._run.material

    @property
    def state(self) -> State:
        """The bodies now."""
        return self._run.state

    @property
    def result(self) -> dict:
        return self._run.result

    @property
    def experiment(self) -> RunLoop:
        """The underlying engine-level run (series, ledger, simulation)."""
        return self._run
