"""Running a study: expand the spec into tasks, skip what the store has, run the rest.

Executors (no scheduler of our own: the standard library's process pool, or Ray):

* ``"local"`` (default): a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers``
  processes (default: the machine's cores). Collections first; then trainings (at most
  ``workers // train_threads`` at once, each on its ``train_threads`` torch threads) while
  the evaluations of every finished training fan out over the free processes (one torch
  thread each), so every core is busy in every stage.
* ``"ray"`` (``pip install efb_pin[ray]``): the same task functions as Ray tasks with
  resource requests (a training asks for ``train_threads`` CPUs, everything else for one),
  on a local Ray started for the run or on a cluster (``ray_address``). Artefacts live in
  the store folder, which every node must see at the same path (shared storage, e.g. NFS):
  the store is content-addressed files (HDF5, safetensors, JSON) meant to outlive the run
  and be reused by the next one, which Ray's object store (in memory, per job) is not.

Every task fixes its own thread count, so results do not depend on where they ran: the
local and the Ray executor give bit-identical files (a test checks it).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import defaultdict
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from .._stop import check_stop, stop_pending
from ..errors import InvalidInput, check_choice
from .spec import StudySpec
from .tasks import CollectTask, EvalTask, PlannedUpperTask, RecordTask, TrainTask

__all__ = ["EXECUTORS", "Plan", "expand", "run"]

EXECUTORS = ("local", "ray")

# Seconds per unit on the 2-core development machine, used until the store has measured
# rates of its own (rates.json, refreshed after every run).
DEFAULT_RATES = {
    "collect_per_demo": 1.3,
    "train_mlp_per_epoch": 0.25,
    "train_lstm_per_epoch": 2.0,
    # a bfloat16 study's trainings (spec precision): float32's until the store measures them
    "train_mlp_bfloat16_per_epoch": 0.25,
    "train_lstm_bfloat16_per_epoch": 2.0,
    "eval_per_trial": 1.0,
}


def _train_rate(task) -> str:
    """The rates' key of a training: its network's, and its precision's if not float32."""
    return f"train_{task.network}{task.precision_suffix()}_per_epoch"


@dataclass
class Plan:
    """The tasks of a spec, deduplicated, and which evaluations make up each part."""

    spec: StudySpec
    collects: list[CollectTask] = field(default_factory=list)
    records: list[RecordTask] = field(default_factory=list)
    trains: list[TrainTask] = field(default_factory=list)
    evals: list[EvalTask] = field(default_factory=list)
    parts: dict[str, list[EvalTask]] = field(default_factory=dict)
    planned: list[PlannedUpperTask] = field(default_factory=list)  # the parts' planned layers

    def data_tasks(self) -> list:
        """What the trainings and evaluations read: collections, recordings, planned layers."""
        return [*self.collects, *self.records, *self.planned]

    def all_tasks(self) -> list:
        return [*self.data_tasks(), *self.trains, *self.evals]


def expand(spec: StudySpec) -> Plan:
    """The tasks of ``spec`` in dependency order (shared tasks appear once)."""
    from .store import UPPER_INDEX

    plan = Plan(spec)
    seen: set = set()

    def add(lst, task):
        if task not in seen:
            seen.add(task)
            lst.append(task)
        return task

    def data_of(chars, n_demos):
        return tuple(add(plan.collects, CollectTask(c, n_demos, spec.collection_seed,
                                                    spec.robot))
                     for c in chars)

    for part in spec.parts:
        cells = []
        n_rec = spec.part_recordings(part)
        for net in part.networks:
            for content in part.contents:
                for timing in part.train_timings:
                    for ts in part.teaching_sets(spec.train_char):
                        n_demos, n_val = spec.set_counts(ts)
                        data = data_of(ts.characters, n_demos)
                        for seed in part.seeds:
                            tr = add(plan.trains, TrainTask(data, net, content, timing, seed,
                                                            spec.epochs, spec.train_threads,
                                                            n_val, spec.precision))
                            for char in part.characters:
                                uppers = []  # the character's upper layers, in the part's order
                                for source in part.uppers:
                                    if source == "replayed":
                                        uppers += [add(plan.records, RecordTask(
                                            char, spec.collection_seed, UPPER_INDEX + r,
                                            spec.robot))
                                            for r in range(n_rec)]
                                    else:  # one planned layer, and the recording it is
                                        # measured against (its document holds the distance)
                                        pl = PlannedUpperTask(char, spec.collection_seed,
                                                              spec.robot)
                                        add(plan.records, pl.reference)
                                        uppers.append(add(plan.planned, pl))
                                for rec in uppers:
                                    for run in part.runs:
                                        cells.append(add(plan.evals, EvalTask(
                                            tr, rec, run, spec.part_trials(part))))
        plan.parts[part.name] = cells
    return plan


RECENT_RUNS = 5
"""How many runs' measured rates ``rates.json`` keeps per task kind; the estimate uses their
median, so one run measured under load (a rate 2-3x the usual) does not move it."""


def _rates() -> dict:
    """Seconds per unit of each task kind (CPU seconds over the task's threads, see
    :func:`_measure`): the median of the last :data:`RECENT_RUNS` runs' measurements in the
    store's ``rates.json`` (``{"recent": {kind: [...]}}``; a file of the older flat form
    counts as one run), else :data:`DEFAULT_RATES`."""
    import statistics

    rates = dict(DEFAULT_RATES)
    for k, vals in _recent_rates().items():
        if vals:
            rates[k] = float(statistics.median(vals))
    return rates


def _recent_rates() -> dict[str, list[float]]:
    from .store import cache_dir

    try:
        doc = json.loads((cache_dir() / "rates.json").read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict):
        return {}
    recent = doc.get("recent", {k: [v] for k, v in doc.items() if k != "recent"})
    out = {}
    for k in DEFAULT_RATES:
        vals = recent.get(k, []) if isinstance(recent, dict) else []
        if isinstance(vals, list):
            good = [float(v) for v in vals if isinstance(v, (int, float))
                    and not isinstance(v, bool) and 0 < v < 1e6]
            out[k] = good[-RECENT_RUNS:]
    return out


def estimate(task, rates: dict) -> float:
    """Estimated seconds of one task (from measured rates where the store has them)."""
    if isinstance(task, CollectTask):
        return rates["collect_per_demo"] * task.n_demos
    if isinstance(task, (RecordTask, PlannedUpperTask)):  # a plan's IK: about a recording's
        return rates["collect_per_demo"]
    if isinstance(task, TrainTask):
        return rates[_train_rate(task)] * task.epochs
    passes = 2 if (task.run.feedback and task.run.reading == "two_pass") else 1
    return rates["eval_per_trial"] * task.trials * (1 + 0.3 * (passes - 1))


def remaining(plan: Plan, workers: int | None = None) -> dict:
    """What the store still lacks of ``plan`` and how long it should take: ``{"tasks":
    [(task, done)], "counts": {kind: [done, to do]}, "task_seconds", "wall_seconds" (task
    time over ``workers`` processes, default every core), "workers", "rates"}``. The dry run
    prints it; a study records it at its start (``timings.json``: ``estimate``), so that
    the measured time stands beside the estimate it was given."""
    rates = _rates()
    tasks, todo = [], 0.0
    counts = defaultdict(lambda: [0, 0])
    for t in plan.all_tasks():
        done = t.done()
        kind = type(t).__name__.replace("Task", "").lower()
        counts[kind][0 if done else 1] += 1
        if not done:
            todo += estimate(t, rates)
        tasks.append((t, done))
    workers = workers or os.cpu_count() or 1
    return {"tasks": tasks, "counts": dict(counts), "task_seconds": todo,
            "wall_seconds": todo / workers, "workers": workers, "rates": rates}


def dry_run(plan: Plan) -> str:
    """A listing of every task, whether the store has it, and the remaining time."""
    r = remaining(plan)
    lines = [f"{'done' if done else 'todo'}  {t.label}" for t, done in r["tasks"]]
    summary = ", ".join(f"{k}: {d} done / {n} to do" for k, (d, n) in r["counts"].items())
    todo, workers, rates = r["task_seconds"], r["workers"], r["rates"]
    lines.append(f"# {summary}")
    lines.append(f"# remaining: ~{todo / 60:.1f} min of task time, ~{todo / 60 / workers:.1f} min "
                 f"on {workers} processes (rates: {json.dumps(rates)})")
    return "\n".join(lines)


# ------------------------------------------------------------------------- task functions


def _worker_init(store: str) -> None:
    os.environ["EFB_PIN_CACHE"] = store
    import torch

    torch.set_num_threads(1)


def _pool_worker_init(store: str) -> None:
    """A local worker: the study's settings, and Ctrl-C left to the main process (a terminal
    sends SIGINT to the whole process group; the main process ends the workers itself)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_init(store)


def _do(task, store: str, *_deps):
    """Run one task in a worker (the same function for the pool and for Ray): its result,
    its wall ``seconds`` and ``cpu_seconds``, the CPU time of this process (every thread)."""
    _worker_init(store)
    t0, c0 = time.perf_counter(), time.process_time()
    if isinstance(task, EvalTask):
        out = task.execute()
    elif isinstance(task, TrainTask):
        out = task.run()
    else:
        task.run()
        out = {}
    return {"task": task, "result": out, "seconds": time.perf_counter() - t0,
            "cpu_seconds": time.process_time() - c0}


# ------------------------------------------------------------------------- executors


def run(
    spec: StudySpec,
    out: str | os.PathLike,
    executor: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    store: str | os.PathLike | None = None,
    progress: bool = True,
    report: bool = True,
    train: bool = True,
    layers: str | os.PathLike | None = None,
    save_layers: str | os.PathLike | None = None,
    trainings_first: bool = False,
) -> dict:
    """Run ``spec`` and write its results, tables, figures and report into ``out``.

    ``store`` is the content-addressed store (default: ``$EFB_PIN_CACHE`` or the user cache).
    With ``train=False`` nothing is trained: only the evaluations of trainings the store
    already holds are run (e.g. while the trainings run elsewhere); the report then covers
    what is there and lists what is missing. Results, tables and the report are rewritten as
    evaluations finish (at most once a minute) and once at the end, so an interrupted study
    leaves the report of what it finished. ``layers`` is a folder of committed lower layers
    (:mod:`.layers`): those the store lacks are checked and installed first, so that with
    ``train=False`` a committed result is re-evaluated without training; ``save_layers``
    a folder into which the study's trained lower layers are copied as they finish (with
    the local executor: when an evaluation after the training finishes, at most once a
    minute; and as soon as a training finishes) and at the end, so that a stopped study
    keeps the layers it trained. The local executor runs the evaluations of what is already
    trained before it starts a training (their results are what a user reads first);
    ``trainings_first=True`` starts every training first instead, longest first, and
    evaluates in the slots the trainings leave, for a run that may be cut short (a session,
    a preemptible machine): the trainings are the part that costs hours to redo, and with
    ``save_layers`` each is kept as it finishes.
    Returns ``{"plan": Plan, "docs": {eval key: document}, "missing": [...], "timings": {...}}``.
    """
    check_choice("executor", executor, EXECUTORS)
    if executor == "ray" and ray_address:
        check_ray_address(ray_address)  # before any work: Ray itself retries for minutes
    if trainings_first and executor != "local":
        raise InvalidInput(f"trainings_first=True orders the local executor's tasks; "
                           f"executor={executor!r} schedules its own (use executor='local')")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InvalidInput(f"workers={workers!r} must be an int >= 1")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InvalidInput(f"--out {out} exists and is not a folder")
    if layers is not None and not Path(layers).is_dir():
        raise InvalidInput(f"--layers {layers} is not a folder of committed lower layers")
    if save_layers is not None and Path(save_layers).exists() and not Path(save_layers).is_dir():
        raise InvalidInput(f"--save-layers {save_layers} exists and is not a folder")
    if spec.precision != "float32" and executor == "local":
        from ..learning.train import bfloat16_supported

        if train and not bfloat16_supported():  # here, not in the first training's worker
            raise InvalidInput(
                f"the study's precision={spec.precision!r} needs a CPU that multiplies it "
                f"(AVX-512 BF16 or AMX); this one does not: set precision = \"float32\"")
    from .store import cache_dir

    if store is not None:
        os.environ["EFB_PIN_CACHE"] = str(Path(store).resolve())
    store = str(cache_dir().resolve())
    out.mkdir(parents=True, exist_ok=True)
    plan = expand(spec)
    workers = workers or os.cpu_count() or 1
    t_start = time.perf_counter()
    installed = []
    if layers is not None:
        from .layers import install_layers

        installed = [{"cell": i.cell, "match": i.match,
                      "normalizer_difference": i.normalizer_difference}
                     for i in install_layers(plan, layers)]
    start = remaining(plan, workers)  # the dry run's estimate, kept beside the measured time
    estimate_at_start = {"task_seconds": round(start["task_seconds"], 1),
                         "wall_seconds": round(start["wall_seconds"], 1),
                         "workers": workers, "rates": start["rates"],
                         "to_do": {k: n for k, (_, n) in start["counts"].items()}}
    # the training floor's rate, measured first, in the study's precision
    rate = matmul_rate(spec.train_threads, spec.precision)
    # [time of the last write, how long it took]: the outputs of a big study (figures of
    # 36 characters, hundreds of evaluations read back) take a while to write, so the
    # intermediate ones are written at most every 60 s and never take over 10 % of a core
    last_write = [time.perf_counter(), 0.0]

    # lower layers saved into save_layers so far: each as soon as an evaluation after its
    # training finishes (at most once a minute, local executor), so that a study stopped
    # half-way (a session's end, a SIGTERM) keeps every layer it trained; the rest at the end
    saved: list[str] = []
    last_save = [-math.inf]

    def save_finished_layers(final: bool) -> None:
        if save_layers is None or (not final and time.perf_counter() - last_save[0] < 60.0):
            return
        from .layers import save_layers as save

        saved.extend(save(plan, save_layers))
        last_save[0] = time.perf_counter()

    def outputs(final: bool, stage_seconds=None) -> dict | None:
        if not final:
            save_finished_layers(False)
        now = time.perf_counter()
        if not final and not (report and now - last_write[0] > max(60.0, 10 * last_write[1])):
            return None
        docs = {ev.key(): ev.execute() for ev in plan.evals if ev.done()}  # read back
        missing = [ev.label for ev in plan.evals if not ev.done()]
        timings = {"stages": dict(stage_seconds or {}),
                   "wall_seconds": now - t_start,
                   "executor": executor, "workers": workers, "complete": not missing,
                   "estimate": estimate_at_start,
                   "training": _training_floor(measured_box.get("m", {}), rate),
                   **({"installed_layers": installed} if installed else {})}
        if report:
            from .report import write_study_outputs

            write_study_outputs(out, plan, docs, timings, missing)
            last_write[:] = [time.perf_counter(), time.perf_counter() - now]
        return {"plan": plan, "docs": docs, "missing": missing, "timings": timings}

    measured_box: dict = {}
    if executor == "local":
        stage_seconds, measured = _run_local(plan, store, workers, progress, train, outputs,
                                             measured_box, trainings_first,
                                             lambda: save_finished_layers(True), start)
    else:
        stage_seconds, measured = _run_ray(plan, store, workers, ray_address, progress, train,
                                           start)
        measured_box["m"] = measured
    _update_rates(measured)
    res = outputs(True, stage_seconds)
    if save_layers is not None:
        save_finished_layers(True)
        res["timings"]["saved_layers"] = saved
    return res


def _update_rates(measured: dict) -> None:
    """Add this run's mean rate of each task kind to the store's ``rates.json``, keeping
    the last :data:`RECENT_RUNS` per kind (see :func:`_rates`)."""
    from .._io import write_text_atomic
    from .store import cache_dir

    if not measured:
        return
    recent = _recent_rates()
    for k, vals in measured.items():
        if vals and k in DEFAULT_RATES:
            recent[k] = [*recent.get(k, []), sum(vals) / len(vals)][-RECENT_RUNS:]
    doc = {**_median_of(recent), "recent": recent}
    write_text_atomic(cache_dir() / "rates.json", json.dumps(doc, indent=1) + "\n", overwrite=True)


def _median_of(recent: dict) -> dict:
    import statistics

    return {k: float(statistics.median(v)) for k, v in recent.items() if v}


def matmul_rate(threads: int, precision: str = "float32", seconds: float = 0.3) -> float:
    """FLOP/s of a (4096, 200) @ (200, 200) product (the lower layers' shape) in
    ``precision`` (float32 or bfloat16) on ``threads`` torch threads, best of repeated
    timings."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    dtype = {"float32": torch.float32, "bfloat16": torch.bfloat16}[precision]
    try:
        a, b = torch.randn(4096, 200, dtype=dtype), torch.randn(200, 200, dtype=dtype)
        a @ b
        best, end = float("inf"), time.perf_counter() + seconds
        while time.perf_counter() < end:
            t0 = time.perf_counter()
            for _ in range(10):
                a @ b
            best = min(best, (time.perf_counter() - t0) / 10)
    finally:
        torch.set_num_threads(before)
    return 2 * 4096 * 200 * 200 / best


def _training_floor(measured: dict, rate: float) -> dict:
    """The training stage against its floor: the recipe's FLOPs over the matrix-multiply
    rate (:func:`matmul_rate`) in the study's precision."""
    secs, flops = measured.get("train_seconds", []), measured.get("train_flops", [])
    out = {"matmul_gflops": rate / 1e9, "trainings": len(secs)}  # in the study's precision
    if secs:
        floor = sum(flops) / rate
        out.update(seconds=sum(secs), flops=sum(flops), floor_seconds=floor,
                   over_floor=sum(secs) / floor)
    return out


def _measure(measured: dict, task, seconds: float, result, cpu_seconds: float | None = None
             ) -> None:
    """Add a finished task's rates to ``measured``. The dry run's rates come from its CPU
    time over its threads, not its wall time: a task that shared its core with other work
    (a machine under load) used as much CPU as on an idle one but took longer, and the
    estimate is for a worker that has its core (wall time when the CPU time is unknown)."""
    threads = task.threads if isinstance(task, TrainTask) else 1
    busy = seconds if cpu_seconds is None else cpu_seconds / threads
    if isinstance(task, CollectTask):
        measured["collect_per_demo"].append(busy / task.n_demos)
    elif isinstance(task, TrainTask) and result.get("seconds"):
        measured[_train_rate(task)].append(busy / task.epochs)
        measured["train_seconds"].append(result["seconds"])  # wall: against the floor
        measured["train_flops"].append(result["flops"])
    elif isinstance(task, EvalTask):
        measured["eval_per_trial"].append(busy / task.trials)


class _Progress:
    """The whole study's bar (weighted by estimated task time: its ETA is the study's) and
    the current training's epoch bar (read from its run folder). Off a terminal (a log)
    the study's bar prints a line now and then and the current one stays quiet."""

    def __init__(self, plan: Plan, enabled: bool, start: dict | None = None):
        """``start``: :func:`remaining`'s answer for ``plan`` when the caller has it (the
        study's estimate at its start), so the store is not walked twice."""
        from .._progress import progress_bar

        start = start if start is not None else remaining(plan)
        self.rates = start["rates"]
        self.todo = {t: estimate(t, self.rates) for t, done in start["tasks"] if not done}
        total = sum(self.todo.values())
        self.enabled = enabled
        self.bar = progress_bar(total=round(total), desc=f"study {plan.spec.name}", unit="s",
                                disable=not enabled, position=0,
                                # n_fmt/total_fmt, not {total:.0f}: tqdm sets total to None
                                # once n passes it (the estimates are estimates), and a format
                                # spec on None raises at the very end of a finished study
                                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} task-s "
                                           "[{elapsed}<{remaining}] {postfix}")
        # log=False: in a log, its lines every poll would bury the study's
        self.sub = progress_bar(total=1, desc="current", disable=not enabled, position=1,
                                leave=False, log=False)
        self.running: list = []

    def started(self, task) -> None:
        self.running.append(task)

    def finished(self, task) -> None:
        if task in self.running:
            self.running.remove(task)
        self.bar.update(round(self.todo.pop(task, 0.0)))
        self.bar.set_postfix_str(task.label[:60])

    def poll(self) -> None:
        if not self.enabled:
            return
        trains = [t for t in self.running if isinstance(t, TrainTask)]
        if trains:
            t = trains[0]
            from .._io import partial_dir

            run_dir, _ = t.status()
            epoch = 0
            for d in ((partial_dir(run_dir), run_dir) if run_dir is not None else ()):
                try:  # a training writes into <run_dir>.partial until it is finished
                    epoch = json.loads((d / "last.json").read_text()).get("epoch", 0)
                    break
                except (OSError, ValueError, TypeError, AttributeError):
                    continue
            self.sub.reset(total=t.epochs)
            self.sub.update(epoch)
            self.sub.set_description(t.label[:50])
        elif self.running:
            self.sub.reset(total=len(self.running))
            self.sub.set_description(f"{len(self.running)} running: {self.running[0].label[:40]}")

    def close(self) -> None:
        self.sub.close()
        self.bar.close()


def _run_local(plan: Plan, store: str, workers: int, progress: bool, train: bool = True,
               outputs=None, measured_box=None, trainings_first: bool = False,
               trained=None, start: dict | None = None):
    import multiprocessing as mp

    measured = defaultdict(list)
    if measured_box is not None:
        measured_box["m"] = measured
    stage_seconds: dict[str, float] = defaultdict(float)
    prog = _Progress(plan, progress, start)
    # spawn, not fork: torch and OpenMP do not survive a fork of a process that used them
    ctx = mp.get_context("spawn")
    os.environ["EFB_PIN_CACHE"] = store
    max_trainings = max(1, workers // plan.spec.train_threads)
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pool_worker_init,
                               initargs=(store,))
    try:
        running: dict = {}

        def submit(task):
            prog.started(task)
            running[pool.submit(_do, task, store)] = task

        def drain(until_empty: bool, on_done=None):
            while running:
                done, _ = wait(list(running), timeout=0.5, return_when=FIRST_COMPLETED)
                check_stop()  # a SIGINT/SIGTERM under efb_pin._stop stops the study here
                prog.poll()
                for f in done:
                    task = running.pop(f)
                    res = f.result()  # a failed task stops the study with its error
                    kind = type(task).__name__.replace("Task", "").lower()
                    stage_seconds[kind] += res["seconds"]
                    _measure(measured, task, res["seconds"], res["result"],
                             res.get("cpu_seconds"))
                    prog.finished(task)
                    if on_done:
                        on_done(task)
                    if isinstance(task, EvalTask) and outputs is not None:
                        outputs(False, stage_seconds)
                    elif isinstance(task, TrainTask) and trained is not None:
                        trained()  # its layer saved now: the next event may be an hour away
                if not until_empty and done:
                    return

        for t in plan.data_tasks():
            if not t.done():
                submit(t)
        drain(True)
        evals_of = defaultdict(list)
        for ev in plan.evals:
            evals_of[ev.train].append(ev)
        pending_trains = [t for t in plan.trains if not t.done()] if train else []
        # longest first (the LSTMs before the MLPs): on few workers the study's wall time is
        # the longest worker's queue, and starting the long trainings first shortens it
        # (stable: ties keep the plan's order, so the schedule is the same run to run)
        rates = _rates()
        pending_trains.sort(key=lambda t: estimate(t, rates), reverse=True)
        ready = [ev for t in plan.trains if t.done() for ev in evals_of[t] if not ev.done()]

        def after(task):
            if isinstance(task, TrainTask):
                ready.extend(ev for ev in evals_of[task] if not ev.done())

        def start_trainings():
            n_train = sum(isinstance(t, TrainTask) for t in running.values())
            while pending_trains and n_train < max_trainings and len(running) < workers:
                submit(pending_trains.pop(0))
                n_train += 1

        while pending_trains or ready or running:
            # by default evaluations first: they take seconds and their results are what
            # users read; trainings_first: the hours of training before anything else
            if trainings_first:
                start_trainings()
            while ready and len(running) < workers:
                submit(ready.pop(0))
            start_trainings()
            if running:
                drain(False, after)
    except KeyboardInterrupt:
        # A stop: do not wait for the running tasks (a training can take an hour). Queued
        # tasks are cancelled and the workers ended; every task that finished is already in
        # the store (written atomically; an ended training leaves only its .partial folder),
        # so the same command resumes without redoing it.
        workers_now = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)  # (this forgets the processes)
        _end_workers(workers_now)
        raise
    except BaseException:
        # a failed task: the others running finish and are stored, nothing new starts
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        prog.close()
    return dict(stage_seconds), measured


def check_ray_address(address: str, timeout: float = 5.0) -> None:
    """Refuse, in at most ``timeout`` s, a Ray address (``host:port`` or ``ray://host:port``)
    where nothing listens: Ray's own connection attempt retries for about two minutes
    before it fails. ``"auto"`` and ``"local"`` are left to Ray."""
    import socket

    from ..errors import EfbPinError

    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InvalidInput(f"--ray-address {address!r} must be host:port, ray://host:port, "
                           "'auto' or 'local'")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise EfbPinError(f"cannot connect to the Ray cluster at {address!r}: nothing answers "
                          f"at {host}:{port} ({exc.strerror or exc})") from None


def _end_workers(procs: list, grace: float = 1.0) -> None:
    """Terminate a pool's worker processes, then kill any still alive after ``grace`` s.

    ``ProcessPoolExecutor`` has no public way to end running work; its ``_processes`` map
    (pid -> process, a CPython detail stable since 3.2, emptied by ``shutdown``) is the only
    handle on the workers: the caller reads it before the shutdown.
    """
    for p in procs:
        if p.is_alive():
            p.terminate()
    end = time.perf_counter() + grace
    for p in procs:
        p.join(max(0.0, end - time.perf_counter()))
        if p.is_alive():
            p.kill()
            p.join(0.5)


def _run_ray(plan: Plan, store: str, workers: int, address: str | None, progress: bool,
             train: bool = True, start: dict | None = None):
    try:
        import ray
    except ImportError as exc:
        raise InvalidInput(
            "executor='ray' needs Ray: pip install 'efb_pin[ray]' (or pip install ray)"
        ) from exc
    measured = defaultdict(list)
    stage_seconds: dict[str, float] = defaultdict(float)
    started_here = not ray.is_initialized()
    if started_here:
        env = {"env_vars": {"EFB_PIN_CACHE": store}}
        if address:
            try:
                ray.init(address=address, runtime_env=env, log_to_driver=False)
            except Exception as exc:  # noqa: BLE001 - Ray raises many kinds; one line for all
                from ..errors import EfbPinError

                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise EfbPinError(f"cannot connect to the Ray cluster at {address!r}: "
                                  f"{first[:300]}") from None
        else:
            ray.init(num_cpus=workers, runtime_env=env, include_dashboard=False,
                     log_to_driver=False)
    prog = _Progress(plan, progress, start)
    try:
        one = ray.remote(num_cpus=1)(_do)
        trainer = ray.remote(num_cpus=plan.spec.train_threads)(_do)
        refs: dict = {}
        data_refs = [one.remote(t, store) for t in plan.data_tasks() if not t.done()]
        train_ref = {}
        for t in plan.trains:
            if not t.done() and train:
                train_ref[t] = trainer.remote(t, store, *data_refs)
                refs[train_ref[t]] = t
                prog.started(t)
        for ev in plan.evals:
            if not ev.done() and (ev.train in train_ref or ev.train.done()):
                deps = [train_ref[ev.train]] if ev.train in train_ref else data_refs
                refs[one.remote(ev, store, *deps)] = ev
                prog.started(ev)
        ray.get(data_refs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=0.5)
            if stop_pending():  # end the cluster's work of this study, then stop
                for r in pending:
                    ray.cancel(r, force=True)
                check_stop()
            prog.poll()
            for r in done:
                res = ray.get(r)
                task = refs[r]
                kind = type(task).__name__.replace("Task", "").lower()
                stage_seconds[kind] += res["seconds"]
                _measure(measured, task, res["seconds"], res["result"], res.get("cpu_seconds"))
                prog.finished(task)
    finally:
        prog.close()
        if started_here:
            ray.shutdown()
    return dict(stage_seconds), measured
