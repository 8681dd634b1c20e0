"""Monte-Carlo docking campaigns: the paper's §7 protocol, many trials in parallel processes.

Trials run through a trial back end (the simulator, found by entry point) in worker processes
started with ``spawn`` (EGL rendering does not survive ``fork``), or as Ray tasks. Trial ``i``
uses seed ``seed + i``; which trials have the perturbation thruster on is drawn from ``seed``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import multiprocessing as mp
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config, config_from_dict
from .provenance import provenance

#: The paper's results (§7): 11 of 12 docked, spread at the 0.7 m waypoint, mean docking time.
PAPER_SIGMA: dict[str, float] = {
    "north_m": 0.0207,
    "east_m": 0.0376,
    "down_m": 0.019,
    "yaw_deg": 0.76,
}
PAPER: dict[str, Any] = {
    "trials": 12,
    "docked": 11,
    "success_rate": 11 / 12,
    "sigma": PAPER_SIGMA,
    "mean_phase2_time_s": 115.0,
}


def trial_plan(trials: int, seed: int, perturbed_fraction: float) -> list[tuple[int, bool]]:
    """(seed, perturbation) of every trial: ``round(F * N)`` of them perturbed, chosen by ``seed``."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, is {trials}")
    if not 0.0 <= perturbed_fraction <= 1.0:
        raise ValueError(f"perturbed_fraction must be in [0, 1], is {perturbed_fraction}")
    n_pert = int(round(perturbed_fraction * trials))
    flags = np.zeros(trials, dtype=bool)
    flags[np.random.default_rng(seed).permutation(trials)[:n_pert]] = True
    return [(seed + i, bool(flags[i])) for i in range(trials)]


#: One thread per worker for the libraries that would otherwise start one per core each
#: (Mesa's llvmpipe renderer, OpenMP / BLAS): K workers on K cores, not K x cores threads.
#: Measured with two trials side by side on 2 cores: 20 s each instead of 23 s.
WORKER_THREAD_ENV = {
    "LP_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}


def _init_worker() -> None:
    """Worker start-up (before any trial): SIGINT ignored, one thread per library (see
    WORKER_THREAD_ENV).

    A terminal's Ctrl-C reaches the whole process group: only the parent handles it (it stops
    the workers, :func:`_stop_workers`); a worker that took it too printed a KeyboardInterrupt
    traceback of its own.
    """
    import os

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # spawned while the parent held SIGINT blocked (see _no_sigint): now ignored, let it in
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    for k, v in WORKER_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover - OpenCV is a dependency
        pass


def _pool_trial(
    cfg_dict: dict[str, Any],
    seed: int,
    perturbation: bool,
    backend: str,
    out_dir: str | None,
    profile: str = "nominal",
) -> dict[str, Any]:
    """:func:`_run_one` in a pool worker. SIGTERM (the parent stopping the campaign) stops a
    running trial in an orderly way (``SystemExit`` from the trial back end); the worker then
    ends, rather than take the next trial from the pool's queue."""
    import os

    try:
        return _run_one(cfg_dict, seed, perturbation, backend, out_dir, profile)
    except SystemExit as err:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(err.code if isinstance(err.code, int) else 143)


@contextlib.contextmanager
def _no_sigint() -> Iterator[None]:
    """SIGINT held back (blocked, not lost) in this thread: worker processes spawned meanwhile
    start with it blocked, so a Ctrl-C while they import cannot interrupt them before
    :func:`_init_worker` ignores it; the parent takes a pending one when this ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


#: How long stopped workers get to end after SIGTERM before they are killed [s].
STOP_GRACE_S = 5.0


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Stop the pool at once: pending trials cancelled, running ones not waited for — each
    worker gets SIGTERM (a trial in its loop stops with a neutral command, as ``iauv dock``
    does), then SIGKILL after :data:`STOP_GRACE_S`. Another Ctrl-C meanwhile is held back."""
    with _no_sigint():
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        deadline = time.monotonic() + STOP_GRACE_S
        for proc in procs:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)


def _run_one(
    cfg_dict: dict[str, Any],
    seed: int,
    perturbation: bool,
    backend: str,
    out_dir: str | None,
    profile: str = "nominal",
) -> dict[str, Any]:
    from .backends import load_backend

    be = load_backend(backend)
    cfg = config_from_dict(cfg_dict)
    # the plant profile is drawn by the trial back end from the trial's seed (nominal: none)
    extra: dict[str, Any] = {"profile": profile} if profile != "nominal" else {}
    try:
        return be.run_trial(
            cfg, be.TrialOptions(seed=seed, perturbation=perturbation, **extra), out_dir
        )
    except Exception as err:  # a crashed trial is a result, not a lost campaign
        return {
            "seed": seed,
            "perturbation": perturbation,
            "profile": profile,
            "outcome": "ERROR",
            "error": repr(err),
            "docked": False,
            "false_docked": False,
            "collisions": 0,
        }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Campaign statistics over the per-trial reports."""
    n = len(rows)
    success = [
        r
        for r in rows
        if r.get("outcome") == "DOCKED" and r.get("docked") and not r.get("false_docked")
    ]
    errs = [r["prewaypoint_error"] for r in rows if r.get("prewaypoint_error")]

    def sd(key: str, scale: float = 1.0) -> float | None:
        v = [e[key] * scale for e in errs]
        return float(np.std(v, ddof=1)) if len(v) > 1 else None

    def mean(key: str) -> float | None:
        v = [r[key] for r in success if r.get(key) is not None]
        return float(np.mean(v)) if v else None

    fb = [r.get("mpc_fallback_fraction", 0.0) or 0.0 for r in rows]
    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[r.get("outcome", "?")] = outcomes.get(r.get("outcome", "?"), 0) + 1
    return {
        "trials": n,
        "docked": len(success),
        "false_docked": sum(bool(r.get("false_docked")) for r in rows),
        "collisions": sum(int(r.get("collisions") or 0) for r in rows),
        "trials_with_collision": sum(int(r.get("collisions") or 0) > 0 for r in rows),
        "success_rate": len(success) / n if n else 0.0,
        "perturbed_trials": sum(bool(r.get("perturbation")) for r in rows),
        "outcomes": outcomes,
        "sigma": {
            "north_m": sd("north_m"),
            "east_m": sd("east_m"),
            "down_m": sd("down_m"),
            "yaw_deg": sd("yaw_rad", math.degrees(1.0)),
        },
        "mean_time_to_dock_s": mean("time_to_dock_s"),
        "mean_phase2_time_s": mean("phase2_time_s"),
        "max_mpc_fallback_fraction": float(max(fb)) if fb else 0.0,
        "paper": PAPER,
    }


def trial_timing(row: dict[str, Any]) -> dict[str, float | None]:
    """A trial's ``sim_time_s``, ``wall_time_s`` and ``realtime_factor`` (simulated seconds per
    wall second on the worker that ran it) from its report row.

    ``sim_time_s`` is the row's own, else its ``end_s`` (the vehicle clock at the end of a run
    that started at 0); ``realtime_factor`` is recomputed from the two, so it always equals
    ``sim_time_s / wall_time_s``. A time that is missing or not a finite number is None, and so
    is the factor then or when the wall time is not positive (a crashed trial has no times).
    """
    sim_f = _finite(row.get("sim_time_s", row.get("end_s")))
    wall_f = _finite(row.get("wall_time_s"))
    rtf = sim_f / wall_f if sim_f is not None and wall_f is not None and wall_f > 0 else None
    return {"sim_time_s": sim_f, "wall_time_s": wall_f, "realtime_factor": rtf}


def throughput(
    rows: list[dict[str, Any]],
    workers: int,
    campaign_wall_s: float | None = None,
    ran_now: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The campaign's throughput: simulated seconds per wall second per worker.

    ``realtime_factor_per_worker`` = sum of the trials' ``sim_time_s`` / sum of their
    ``wall_time_s`` (each trial runs on one worker, its set-up and evaluation included), over
    the rows with both times (``timed_trials`` of them). With ``campaign_wall_s`` (the wall
    time of this run of the campaign), ``realtime_factor_campaign_per_worker`` = simulated
    time of the trials run in it (``ran_now``, default all ``rows``) / (``campaign_wall_s`` x
    the workers they kept busy, ``min(workers, len(ran_now))``): what the pool delivered,
    start-up and a worker waiting for the last trial included.
    """
    timed = [t for t in map(trial_timing, rows) if t["realtime_factor"] is not None]
    sim_s = float(sum(t["sim_time_s"] or 0.0 for t in timed))
    wall_s = float(sum(t["wall_time_s"] or 0.0 for t in timed))
    campaign_rtf = None
    now = rows if ran_now is None else ran_now
    if campaign_wall_s is not None and campaign_wall_s > 0 and now:
        now_sim = sum(t["sim_time_s"] or 0.0 for t in map(trial_timing, now))
        campaign_rtf = now_sim / (campaign_wall_s * min(workers, len(now)))
    return {
        "timed_trials": len(timed),
        "sim_time_s": sim_s,
        "trial_wall_time_s": wall_s,
        "realtime_factor_per_worker": sim_s / wall_s if wall_s > 0 else None,
        "workers": workers,
        "campaign_wall_time_s": campaign_wall_s,
        "realtime_factor_campaign_per_worker": campaign_rtf,
    }


def results_table(summary: dict[str, Any], controller: str) -> str:
    """The campaign's results laid out like the paper's §7, beside the paper's numbers."""

    def cm(v: float | None) -> str:
        return "   -  " if v is None else f"{v * 100:6.2f}"

    s, p = summary["sigma"], PAPER_SIGMA
    yaw = "   -  " if s["yaw_deg"] is None else f"{s['yaw_deg']:6.2f}"
    t2 = summary["mean_phase2_time_s"]
    tt = summary["mean_time_to_dock_s"]
    lines = [
        f"{'':28s}{'this (' + controller + ')':>18s}{'paper':>10s}",
        f"{'docked / trials':28s}{summary['docked']:>9d} / {summary['trials']:<6d}{'11 / 12':>10s}",
        f"{'success rate':28s}{summary['success_rate'] * 100:>16.1f} %{PAPER['success_rate'] * 100:>8.1f} %",
        f"{'false DOCKED':28s}{summary['false_docked']:>18d}{'-':>10s}",
        f"{'trials with a collision':28s}{summary['trials_with_collision']:>18d}{'-':>10s}",
        f"{'sigma north [cm]':28s}{cm(s['north_m']):>18s}{p['north_m'] * 100:>10.2f}",
        f"{'sigma east [cm]':28s}{cm(s['east_m']):>18s}{p['east_m'] * 100:>10.2f}",
        f"{'sigma down [cm]':28s}{cm(s['down_m']):>18s}{p['down_m'] * 100:>10.2f}",
        f"{'sigma yaw [deg]':28s}{yaw:>18s}{p['yaw_deg']:>10.2f}",
        f"{'mean phase-2 time [s]':28s}{'-' if t2 is None else f'{t2:.1f}':>18s}{115.0:>10.1f}",
        f"{'mean total time [s]':28s}{'-' if tt is None else f'{tt:.1f}':>18s}{'-':>10s}",
    ]
    return "\n".join(lines)


def run_campaign(
    cfg: Config,
    trials: int,
    seed: int = 0,
    perturbed_fraction: float = 0.5,
    workers: int = 2,
    engine: str = "local",
    out_dir: str | Path | None = None,
    backend: str = "sim",
    keep_trial_outputs: bool = False,
    progress: bool = True,
    resume: bool = False,
    force: bool = False,
    profile: str = "nominal",
) -> dict[str, Any]:
    """Run a campaign; returns ``campaign.json``'s content (also written to ``out_dir``).

    ``profile`` (``nominal``, ``realistic``, ``hard``) is the plant profile every trial draws
    its plant from, with its own seed (see :mod:`sim.profiles`); each row records the draw.
    ``campaign.json`` records the provenance (:func:`~iauv_toolbox.runtime.provenance.provenance`),
    the trials' wall times and the throughput (:func:`throughput`: simulated seconds per wall
    second per worker; each row carries its ``sim_time_s``, ``wall_time_s`` and
    ``realtime_factor``, :func:`trial_timing`).

    With ``out_dir`` every finished trial's row is appended to ``trials.jsonl`` at once, so an
    interrupted campaign loses at most the trials in flight (on Ctrl-C the local engine's
    workers ignore it; this process cancels the pending trials, terminates the running ones
    without waiting for them and lets the ``KeyboardInterrupt`` through); ``resume=True``
    keeps the rows found there and runs only the missing trials (the campaign's identity in
    ``campaign_plan.json`` — configuration, back end, seed, fraction, trial count — must match,
    else :class:`CampaignFolderError` names what differs). A resumed campaign appends to
    ``trials.jsonl`` and leaves ``campaign_plan.json`` as it is. Without ``resume`` a folder
    that already holds a campaign is refused unless ``force`` (which starts it afresh,
    replacing its ``trials.jsonl``). The folder is checked (and created) before any trial runs.

    Raises
    ------
    CampaignFolderError
        ``out_dir`` unusable: not writable, holds another campaign, or (``resume``) missing,
        without ``campaign_plan.json``, with a corrupt or different plan; one line naming the
        folder or file.
    """
    plan = trial_plan(trials, seed, perturbed_fraction)
    cfg_dict = cfg.model_dump(mode="json")
    out = Path(out_dir) if out_dir is not None else None
    done: list[dict[str, Any]] = []
    log_row: Callable[[dict[str, Any]], None] = lambda _r: None  # noqa: E731
    if out is not None:
        ident = {
            "config_sha256": hashlib.sha256(
                json.dumps(cfg_dict, sort_keys=True).encode()
            ).hexdigest(),
            "backend": backend,
            "seed": seed,
            "perturbed_fraction": perturbed_fraction,
            "trials": trials,
        }
        if profile != "nominal":  # (nominal campaigns written before profiles still resume)
            ident["profile"] = profile
        done = open_campaign_folder(out, ident, plan, resume=resume, force=force)
        jsonl = out / "trials.jsonl"
        if not resume:
            (out / "campaign_plan.json").write_text(json.dumps(ident, indent=2))
            jsonl.write_text("")
        elif jsonl.exists() and not jsonl.read_bytes().endswith(b"\n") and jsonl.stat().st_size:
            with jsonl.open("a") as fh:  # a line cut short by the interruption stays on its own
                fh.write("\n")

        def log_row(r: dict[str, Any]) -> None:
            with jsonl.open("a") as f:
                f.write(json.dumps(r, default=_json_default) + "\n")
    elif resume:
        raise CampaignFolderError("resume needs the output folder of the interrupted campaign")
    have = {int(r["seed"]) for r in done}
    todo = [(s, pert) for s, pert in plan if s not in have]

    def trial_dir(s: int) -> str | None:
        return (
            str(out / "trials" / f"seed_{s}") if (out is not None and keep_trial_outputs) else None
        )

    rows: list[dict[str, Any]] = list(done)
    ran_now: list[dict[str, Any]] = []
    wall0 = time.perf_counter()
    bar = _progress(
        len(plan), enabled=progress, desc=f"campaign ({cfg.control.backend})", done=done
    )

    def finished(r: dict[str, Any]) -> None:
        r.update(trial_timing(r))
        rows.append(r)
        ran_now.append(r)
        log_row(r)
        bar(r)

    if engine == "local":
        if workers <= 1:
            for s, pert in todo:
                finished(_run_one(cfg_dict, s, pert, backend, trial_dir(s), profile))
        else:
            ctx = mp.get_context("spawn")
            pool = ProcessPoolExecutor(
                max_workers=workers, mp_context=ctx, initializer=_init_worker
            )
            try:
                with _no_sigint():  # submit() spawns the workers
                    futs = [
                        pool.submit(_pool_trial, cfg_dict, s, p, backend, trial_dir(s), profile)
                        for s, p in todo
                    ]
                for f in as_completed(futs):
                    finished(f.result())
            except BaseException:  # Ctrl-C, a broken pool: the rows so far stay in trials.jsonl
                bar(None)
                _stop_workers(pool)
                raise
            pool.shutdown()
    elif engine == "ray":
        _run_ray(cfg_dict, todo, backend, workers, trial_dir, finished, profile)
    else:
        raise ValueError(f"engine must be 'local' or 'ray', is {engine!r}")
    bar(None)
    campaign_wall_s = time.perf_counter() - wall0
    rows.sort(key=lambda r: r["seed"])
    for r in rows:  # rows kept by --resume from before the fields existed get them too
        r.update(trial_timing(r))
    summary = summarise(rows)
    tp = throughput(rows, workers, campaign_wall_s, ran_now)
    walls = [float(r["wall_time_s"]) for r in rows if r.get("wall_time_s") is not None]
    result = {
        **summary,
        "controller": cfg.control.backend,
        "profile": profile,
        "seed": seed,
        "perturbed_fraction": perturbed_fraction,
        "engine": engine,
        "workers": workers,
        "wall_time_per_trial_s": {
            "mean": float(np.mean(walls)) if walls else None,
            "max": float(np.max(walls)) if walls else None,
        },
        "throughput": tp,
        "provenance": provenance(cfg, profile),
        "rows": rows,
    }
    if out is not None:
        (out / "campaign.json").write_text(json.dumps(result, indent=2, default=_json_default))
        from .plots import plot_campaign_errors

        plot_campaign_errors(rows, out / "campaign_errors.png", PAPER_SIGMA)
    return result


def _run_ray(
    cfg_dict: dict[str, Any],
    plan: list[tuple[int, bool]],
    backend: str,
    workers: int,
    trial_dir: Callable[[int], str | None],
    on_row: Callable[[dict[str, Any]], None],
    profile: str = "nominal",
) -> None:
    """Run ``plan`` as Ray tasks; ``on_row`` gets each trial's report as it finishes."""
    try:
        import ray
    except ImportError as err:
        raise RuntimeError("--engine ray needs Ray: pip install 'iauv_toolbox[ray]'") from err
    started = False
    if not ray.is_initialized():
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1, runtime_env={"env_vars": WORKER_THREAD_ENV})(_run_one)
        pending = [remote.remote(cfg_dict, s, p, backend, trial_dir(s), profile) for s, p in plan]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            on_row(ray.get(ready[0]))
    finally:
        if started:
            ray.shutdown()


class CampaignFolderError(ValueError):
    """A campaign output folder that cannot be used (one line naming the folder or file)."""


#: Files of a campaign in its output folder (a fresh campaign refuses a folder holding any).
CAMPAIGN_FILES = ("campaign_plan.json", "trials.jsonl", "campaign.json", "campaign_errors.png")


def _check_writable(out: Path) -> None:
    from .outputs import folder_problem

    problem = folder_problem(out)
    if problem is not None:
        raise CampaignFolderError(f"{out}: {problem}")


def open_campaign_folder(
    out: Path,
    ident: dict[str, Any],
    plan: list[tuple[int, bool]],
    resume: bool = False,
    force: bool = False,
) -> list[dict[str, Any]]:
    """Check the output folder ``out`` before a campaign starts; returns the rows to keep.

    Writes nothing but the folder itself (and a probe file, removed again). Fresh campaign:
    ``out`` is created and must be writable, and must not hold a campaign already (files in
    :data:`CAMPAIGN_FILES`) unless ``force``. ``resume``: ``out`` and its
    ``campaign_plan.json`` must exist and the plan must be this campaign's (``ident``); the
    rows of ``trials.jsonl`` that are complete trial reports of this plan are returned (the
    last one per seed; a trial that ended ``ERROR``, a line cut short or anything that is not
    a trial report runs again).

    Raises
    ------
    CampaignFolderError
        One line naming the folder or the file that is wrong.
    """
    plan_file, jsonl = out / "campaign_plan.json", out / "trials.jsonl"
    if not resume:
        held = [n for n in CAMPAIGN_FILES if (out / n).exists()]
        if held and not force:
            raise CampaignFolderError(
                f"{out} already holds a campaign ({', '.join(held)}); pass --resume to "
                "continue it or --force to start it afresh (replaces them)"
            )
        _check_writable(out)
        return []
    if not out.is_dir():
        raise CampaignFolderError(
            f"cannot resume: {out} does not exist" if not out.exists() else f"{out}: not a folder"
        )
    if not plan_file.is_file():
        raise CampaignFolderError(
            f"cannot resume: {out} has no campaign_plan.json (not a campaign folder, or one "
            "written before plans were kept); run without --resume into a new folder"
        )
    try:
        old = json.loads(plan_file.read_bytes().decode("utf-8"))
    except OSError as err:
        raise CampaignFolderError(f"{plan_file}: cannot read ({err.strerror or err})") from None
    except (UnicodeDecodeError, ValueError) as err:
        msg = " ".join(str(err).split())
        raise CampaignFolderError(f"{plan_file}: corrupt, not JSON ({msg})") from None
    if not isinstance(old, dict):
        raise CampaignFolderError(
            f"{plan_file}: corrupt, expected a JSON object, found {type(old).__name__}"
        )
    diff = [k for k in ident if old.get(k) != ident[k]]
    if diff:
        raise CampaignFolderError(
            f"cannot resume the campaign in {out}: it differs in {', '.join(diff)} "
            f"(from {plan_file.name}; config_sha256 = the configuration)"
        )
    _check_writable(out)
    if not jsonl.exists():
        return []
    try:
        text = jsonl.read_bytes().decode("utf-8", errors="replace")
    except OSError as err:
        raise CampaignFolderError(f"{jsonl}: cannot read ({err.strerror or err})") from None
    wanted = dict(plan)
    rows: dict[int, dict[str, Any]] = {}
    for line in text.splitlines():
        try:
            r = json.loads(line)
        except (ValueError, RecursionError):
            continue  # a line cut short by the interruption: that trial runs again
        if not _is_trial_row(r):
            continue
        s = r["seed"]
        if s in wanted and r["perturbation"] == wanted[s] and r["outcome"] != "ERROR":
            rows[s] = r
    return list(rows.values())


def _finite(v: Any) -> float | None:
    """``v`` as a float when it is a finite number, else None."""
    return float(v) if _is_number(v) and math.isfinite(v) else None


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _is_trial_row(r: Any) -> bool:
    """A trial report as :func:`summarise` and the plots read it."""
    if not isinstance(r, dict):
        return False
    if not (isinstance(r.get("seed"), int) and not isinstance(r["seed"], bool)):
        return False
    if not isinstance(r.get("perturbation"), bool) or not isinstance(r.get("outcome"), str):
        return False
    for key in ("time_to_dock_s", "phase2_time_s", "mpc_fallback_fraction"):
        if r.get(key) is not None and not _is_number(r[key]):
            return False
    if r.get("collisions") is not None and not (
        isinstance(r["collisions"], int) and not isinstance(r["collisions"], bool)
    ):
        return False
    e = r.get("prewaypoint_error")
    if e is not None and not (
        isinstance(e, dict)
        and all(_is_number(e.get(k)) for k in ("north_m", "east_m", "down_m", "yaw_rad"))
    ):
        return False
    return True


def _progress(
    total: int, enabled: bool, desc: str, done: list[dict[str, Any]] | None = None
) -> Callable[[dict[str, Any] | None], None]:
    if not enabled:
        return lambda _r: None
    from tqdm import tqdm

    done = done or []
    t = tqdm(total=total, initial=len(done), desc=desc, unit="trial")
    ok = [sum(int(r.get("outcome") == "DOCKED") for r in done)]

    def update(row: dict[str, Any] | None) -> None:
        if row is None:
            t.close()
            return
        ok[0] += int(row.get("outcome") == "DOCKED")
        t.set_postfix(docked=ok[0], last=row.get("outcome"))
        t.update(1)

    return update


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def iter_rows(result: dict[str, Any]) -> Iterable[dict[str, Any]]:
    """The per-trial rows of a campaign result."""
    return iter(result["rows"])
