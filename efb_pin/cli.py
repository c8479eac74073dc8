"""The ``efb-pin`` command line: collect, train, run, export, demo, write, study.

Parsing only: each command checks its arguments and its output path before any work and
hands them to the library function that does the work (the demo's own steps are in
:mod:`efb_pin.demo`). Errors end with a one-line message and exit status 2; Ctrl-C and
SIGTERM end with a line saying what was kept (status 130 / 143): the first signal stops
the command at its loops' next safe point (:mod:`efb_pin._stop`), a second one at once.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path

from ._checks import MAX_EPOCHS, MAX_THREADS, MAX_TRIALS, check_int, check_seed
from ._stop import stop_on_signals
from .demo import add_demo_arguments, add_robot_argument, run_demo
from .errors import EfbPinError


def _setup(a):
    """The collection setup of ``--robot`` (None: the default rig's, as it always was)."""
    from .collect import CollectionSetup

    robot = getattr(a, "robot", None)
    return CollectionSetup() if robot is None else CollectionSetup.for_rig(robot)


def _cmd_collect(a) -> int:
    from .collect import collect_demonstrations

    a._hint = _collect_hint  # --demos is bounded by collect_demonstrations (MAX_DEMOS)
    demos = collect_demonstrations(a.char, a.demos, a.seed, out=a.out, overwrite=a.overwrite,
                                   setup=_setup(a), first_index=a.first_index)
    print(f"wrote {len(demos)} demonstrations of {a.char!r} to {a.out}")
    return 0


def _collect_hint(a) -> str:
    from ._io import partial_dir
    from .collect import partial_count

    n = partial_count(a.out)
    if not n:
        return f"nothing was written to {a.out}"
    return (f"{n} finished demonstrations are kept in {partial_dir(a.out)}; run the same "
            "command again to resume")


def _cmd_train(a) -> int:
    from ._io import check_output_dir, partial_dir
    from .recording import load_demonstrations
    from .learning import split_demonstrations, train_lower_layer
    from .learning.train import RUN_FILES
    from .presets import Recipe
    from .run_settings import get_timing

    check_seed(a.seed, "--seed", minimum=-(2**63))  # torch's range
    check_int(a.epochs, "--epochs", 1, MAX_EPOCHS)  # each bound's cost: efb_pin._checks
    for name in ("n_train", "n_val"):
        check_int(getattr(a, name), "--" + name.replace("_", "-"), 1)
    if a.threads is not None:
        check_int(a.threads, "--threads", 1, MAX_THREADS)
    t = get_timing(a.timing)
    recipe = Recipe(epochs=a.epochs, horizon=t.horizon, refresh=t.refresh)
    check_output_dir(a.out, a.overwrite, RUN_FILES, "run folder")
    a._hint = lambda a: (f"nothing was written to {a.out}; the unfinished training is in "
                         f"{partial_dir(a.out)}")
    demos = load_demonstrations(a.data)
    train, val = split_demonstrations(demos, a.n_train, a.n_val)
    res = train_lower_layer(train, val, model=a.model, upper=a.upper, recipe=recipe,
                            seed=a.seed, out_dir=a.out, overwrite=a.overwrite, threads=a.threads)
    print(f"best validation loss {res.best_val_loss:.5f} at epoch {res.best_epoch}; checkpoints in {a.out}")
    return 0


def _cmd_run(a) -> int:
    from .recording import load_demonstrations
    from .evaluation.trials import check_evaluation_dir, diverged_text, evaluate, save_evaluation
    from .operator.characters import check_char
    from .run_settings import FeedbackLaw, RunSettings, get_timing
    from .study import upper_recording
    from .study.tasks import TRIAL_SEED

    check_char(a.char)
    trials = check_int(a.trials, "--trials", 1, MAX_TRIALS)  # its cost: efb_pin._checks
    # the trials use seeds seed + 1000 .. seed + 1000 + trials - 1; without --upper-data the
    # upper recording is collected with the seed (index 100)
    check_seed(a.seed, "--seed", offset=TRIAL_SEED + trials - 1)
    if not a.upper_data:
        from .collect import check_collection_seed
        from .study.store import UPPER_INDEX

        check_collection_seed(a.seed, UPPER_INDEX, "--seed")
    timing = {}
    if a.timing:
        t = get_timing(a.timing)
        timing = {"horizon": t.horizon, "refresh": t.refresh}
    if a.kp is not None:  # one spelling of the gain (kp was an alias of it)
        raise EfbPinError(f"--kp is gone: the proportional gain is --feedback-gain (--feedback-gain "
                          f"{a.kp})")
    law = FeedbackLaw(a.feedback_law, kp=a.feedback_gain, ki=a.ki, kd=a.kd)
    settings = RunSettings(feedback=not a.no_feedback, reading=a.feedback_mode, law=law, **timing)
    check_evaluation_dir(a.out, a.overwrite)
    a._hint = lambda a: f"nothing was written to {a.out}"
    lower = _load_for_run(a, settings)
    if a.upper_data:
        ups = [d for d in load_demonstrations(a.upper_data) if d.character == a.char]
        if not ups:
            raise EfbPinError(f"{a.upper_data} holds no recording of {a.char!r}")
        recording = ups[0]
    else:
        recording = upper_recording(a.char, a.seed, _setup(a))
    info = {"character": a.char, "checkpoint": str(a.checkpoint), "model": lower.kind, "upper_content": lower.upper}
    if a.backend != "torch":  # (the torch runs' stored info stays as it always was)
        info["backend"] = a.backend
    try:
        ev = evaluate(lower, recording, settings, trials, seed=a.seed + TRIAL_SEED, progress=True)
    except KeyboardInterrupt as stop:  # keep the trials that finished (issue 23)
        part = getattr(stop, "evaluation", None)
        if part is not None:
            n = len(part.trials)
            kept = info | {"stopped": True, "trials_requested": trials, "trials_finished": n}
            save_evaluation(a.out, part, recording, kept, overwrite=a.overwrite)
            a._hint = lambda a: (f"kept the {n} of {trials} trials that finished in {a.out} "
                                 "(metrics.json says stopped: true)")
        raise
    paths = save_evaluation(a.out, ev, recording, info, overwrite=a.overwrite)
    print(json.dumps(ev.summary, indent=2))
    print(diverged_text(ev.summary))
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _cmd_study(a) -> int:
    from .study.runner import dry_run, expand, run
    from .study.spec import load_spec

    if a.spec is not None and a.preset is not None:
        raise EfbPinError(f"--spec {a.spec} and --preset {a.preset} both name the study; give one")
    if a.ray_address is not None and a.executor != "ray":
        raise EfbPinError(f"--ray-address {a.ray_address} is for Ray: add --executor ray")
    if a.workers is not None:
        check_int(a.workers, "--workers", 1, MAX_THREADS)  # the dry run's plan uses it too
    spec = load_spec((a.preset or "paper") if a.spec is None else None, a.spec)
    if a.robot is not None:  # the spec's rig replaced: the same study on another arm
        import dataclasses

        spec = dataclasses.replace(spec, robot=a.robot)
    if a.precision is not None:  # the spec's precision replaced: its trainings in bfloat16
        import dataclasses

        spec = dataclasses.replace(spec, precision=a.precision)
    if a.store:
        import os

        os.environ["EFB_PIN_CACHE"] = str(Path(a.store).resolve())
    if a.dry_run:
        print(dry_run(expand(spec)))
        return 0
    a._hint = lambda a: ("every task that finished is in the store; the same command resumes "
                         "the study without redoing them")
    res = run(spec, a.out, executor=a.executor, workers=a.workers, ray_address=a.ray_address,
              progress=not a.quiet, train=not a.no_train, layers=a.layers,
              save_layers=a.save_layers, trainings_first=a.trainings_first)
    t = res["timings"]
    if t.get("installed_layers"):
        print(f"installed {len(t['installed_layers'])} committed lower layers from {a.layers}")
    if t.get("saved_layers"):
        print(f"saved {len(t['saved_layers'])} lower layers into {a.save_layers}")
    print(f"study {spec.name!r}: {len(res['docs'])} evaluations, {t['wall_seconds'] / 60:.1f} min; "
          f"report: {Path(a.out) / 'report.html'}")
    if res["missing"]:
        print(f"{len(res['missing'])} evaluations are missing (their trainings are not in the store)")
    return 0


def _load_for_run(a, settings):
    """The lower layer of ``efb-pin run``: the checkpoint under torch, or under onnxruntime
    (``--backend onnxruntime``: an exported ``.onnx`` file as it is, a checkpoint exported in
    memory with these run settings first)."""
    from .errors import CheckpointError
    from .learning.checkpoint import load_lower_layer

    is_onnx = str(a.checkpoint).endswith(".onnx")
    if is_onnx and a.backend != "onnxruntime":
        raise EfbPinError(f"--checkpoint {a.checkpoint} is an ONNX file: run it with "
                          "--backend onnxruntime")
    if a.backend == "torch":
        return load_lower_layer(a.checkpoint, expect_upper=a.upper,
                                allow_unfinished=a.allow_unfinished)
    from .learning.onnx import OnnxLowerLayer, onnx_bytes

    if is_onnx:
        lower = OnnxLowerLayer(a.checkpoint)
    else:
        torch_lower = load_lower_layer(a.checkpoint, expect_upper=a.upper,
                                       allow_unfinished=a.allow_unfinished)
        lower = OnnxLowerLayer(onnx_bytes(torch_lower, settings))
    if a.upper is not None and lower.upper != a.upper:
        raise CheckpointError(f"{a.checkpoint} holds upper={lower.upper!r} but --upper {a.upper}")
    return lower


def _cmd_export(a) -> int:
    from .interchange import EXPORT_FORMATS, export_dataset, write_gains_yaml

    sources = [n for n in ("checkpoint", "data", "gains") if getattr(a, n) is not None]
    if len(sources) != 1:
        raise EfbPinError("export needs exactly one of --checkpoint RUN (onnx), --data FILE.h5 "
                          f"(lerobot, robomimic), --gains NAME (yaml); got {sources or 'none'}")
    (source,) = sources
    fits = {"checkpoint": ("onnx",), "data": ("lerobot", "robomimic"), "gains": ("yaml",)}
    if a.format not in fits[source]:
        raise EfbPinError(f"--{source} exports as {' or '.join(fits[source])}, not "
                          f"--format {a.format} (formats: {', '.join(EXPORT_FORMATS)})")
    if a.robot is not None and source != "checkpoint":
        raise EfbPinError(f"--robot names the rig of a --checkpoint; --{source} exports "
                          "what it holds")
    if source == "checkpoint":
        from .learning.onnx import export_onnx
        from .run_settings import FeedbackLaw, RunSettings, get_timing

        timing = {}
        if a.timing:
            t = get_timing(a.timing)
            timing = {"horizon": t.horizon, "refresh": t.refresh}
        law = FeedbackLaw(a.feedback_law, kp=a.feedback_gain, ki=a.ki, kd=a.kd)
        settings = RunSettings(feedback=not a.no_feedback, reading=a.feedback_mode, law=law,
                               **timing)
        out = export_onnx(a.checkpoint, a.out, settings, overwrite=a.overwrite,
                          allow_unfinished=a.allow_unfinished, robot=a.robot)
    elif source == "data":
        out = export_dataset(a.data, a.out, a.format, overwrite=a.overwrite)
    else:
        out = write_gains_yaml(a.gains, a.out, overwrite=a.overwrite)
    print(f"wrote {out}")
    return 0


def _cmd_write(a) -> int:
    from .run_settings import FeedbackLaw, RunSettings, get_timing
    from .writing import write_text

    timing = {}
    if a.timing:
        t = get_timing(a.timing)
        timing = {"horizon": t.horizon, "refresh": t.refresh}
    law = FeedbackLaw(a.feedback_law, kp=a.feedback_gain, ki=a.ki, kd=a.kd)
    settings = RunSettings(feedback=not a.no_feedback, reading=a.feedback_mode, law=law, **timing)
    a._hint = lambda a: f"nothing was written to {a.out}"
    # write_text checks the text, its fit on the board, the folder and the checkpoint before
    # any planning or simulation
    res = write_text(a.text, a.checkpoint, a.out, layout=a.layout, height=a.height,
                     settings=settings,
                     seed=a.seed, overwrite=a.overwrite, allow_unfinished=a.allow_unfinished)
    print(f"{res.text!r} written by {a.checkpoint} "
          f"({'w/' if settings.feedback else 'w/o'} feedback), on {'an arc' if a.layout == 'arc' else 'a line'}, "
          f"cap height {res.layout.height * 1e3:g} mm:\n")
    print(res.table())
    if res.run.diverged:
        print(f"\nthe run diverged: {res.run.diverged}")
    print(f"\nmean per-character IoU at 4 mm: {res.mean_iou_4mm:.3f} (2 mm: "
          f"{res.mean_iou_2mm:.3f}); {res.info['duration_s']:.1f} s of writing, planned in "
          f"{res.info['plan_seconds']:.1f} s, run in {res.info['run_seconds']:.1f} s")
    print(f"wrote {res.out_dir}/ (drawing.png, metrics.json, scene.html)")
    return 0


def _add_feedback_arguments(p: argparse.ArgumentParser, run, law) -> None:
    """The error feedback's options, shared by `run` and `write` (defaults: ``run``'s
    reading and ``law``, the paper's)."""
    from .run_settings import LAWS, READINGS

    p.add_argument("--no-feedback", action="store_true")
    p.add_argument("--feedback-mode", default=run.reading, choices=list(READINGS),
                   help=f"the reading of the prediction f^(k+1) (default {run.reading})")
    p.add_argument("--feedback-gain", type=float, default=law.kp,
                   help=f"gain g, the kp of the law (the paper: {law.kp:g})")
    p.add_argument("--feedback-law", default=law.law, choices=list(LAWS),
                   help="law on the error: p (the paper's), pi, pid")
    p.add_argument("--ki", type=float, default=law.ki, help="integral gain [1/s] (pi, pid)")
    p.add_argument("--kd", type=float, default=law.kd, help="derivative gain [s] (pid)")


def build_parser() -> argparse.ArgumentParser:
    from .learning.dataset import UPPER_CONTENTS
    from .presets import GAIN_PRESETS
    from .run_settings import LAWS, READINGS, TIMINGS, FeedbackLaw, RunSettings

    run, law = RunSettings(), FeedbackLaw()  # the defaults

    upper_choices = " | ".join(UPPER_CONTENTS)
    p = argparse.ArgumentParser(prog="efb-pin", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("collect", help="record bilateral demonstrations to HDF5")
    c.add_argument("--char", required=True)
    c.add_argument("--demos", type=int, default=7)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--first-index", type=int, default=0)
    c.add_argument("--out", required=True)
    c.add_argument("--overwrite", action="store_true")
    add_robot_argument(c)
    c.set_defaults(func=_cmd_collect)

    t = sub.add_parser("train", help="train a lower layer on demonstrations")
    t.add_argument("--data", required=True)
    t.add_argument("--model", default="mlp", choices=["mlp", "lstm"])
    t.add_argument("--upper", default="theta,dtheta,tau", choices=list(UPPER_CONTENTS),
                   metavar="CONTENT", help=f"upper-layer content: {upper_choices} (default "
                   "theta,dtheta,tau)")
    t.add_argument("--epochs", type=int, default=1000)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--n-train", type=int, default=5)
    t.add_argument("--n-val", type=int, default=2)
    t.add_argument("--timing", default="paper", choices=list(TIMINGS),
                   help="upper-layer timing the pairs are built with (paper: H = R = 10 network steps)")
    t.add_argument("--threads", type=int, default=None, help="torch threads (recorded)")
    t.add_argument("--out", required=True)
    t.add_argument("--overwrite", action="store_true")
    t.set_defaults(func=_cmd_train)

    r = sub.add_parser("run", help="run a trained lower layer autonomously and evaluate it")
    r.add_argument("--checkpoint", required=True)
    r.add_argument("--char", required=True)
    r.add_argument("--trials", type=int, default=5)
    _add_feedback_arguments(r, run, law)
    r.add_argument("--kp", type=float, default=None, help=argparse.SUPPRESS)  # gone: one line
    r.add_argument("--timing", default=None, choices=list(TIMINGS),
                   help="upper-layer timing at run time (default: the network's training timing)")
    r.add_argument("--upper", default=None, choices=list(UPPER_CONTENTS), metavar="CONTENT",
                   help=f"expected upper-layer content of the checkpoint: {upper_choices}")
    r.add_argument("--upper-data", default=None, help="HDF5 with the upper layer's recording")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--allow-unfinished", action="store_true",
                   help="use a checkpoint of an interrupted training (refused otherwise)")
    r.add_argument("--backend", default="torch", choices=["torch", "onnxruntime"],
                   help="run the network with torch (default) or onnxruntime on one thread "
                   "(a checkpoint is exported in memory; an exported .onnx file runs as it is)")
    r.add_argument("--out", required=True, help="output folder (written whole)")
    r.add_argument("--overwrite", action="store_true")
    add_robot_argument(r)  # the rig of the upper recording collected without --upper-data
    r.set_defaults(func=_cmd_run)

    e = sub.add_parser("export", help="a lower layer as ONNX, demonstrations as LeRobot or "
                       "robomimic datasets, a gain preset as YAML")
    e.add_argument("--checkpoint", default=None, help="a run folder or .safetensors (--format onnx)")
    e.add_argument("--data", default=None, help="a demonstrations HDF5 (--format lerobot | robomimic)")
    e.add_argument("--gains", default=None,
                   help=f"a gain preset, one of {list(GAIN_PRESETS)} (--format yaml)")
    e.add_argument("--format", required=True, choices=["onnx", "lerobot", "robomimic", "yaml"])
    e.add_argument("--out", required=True, help="the .onnx / .yaml file, or the dataset folder")
    e.add_argument("--overwrite", action="store_true")
    e.add_argument("--allow-unfinished", action="store_true",
                   help="export a checkpoint of an interrupted training")
    e.add_argument("--no-feedback", action="store_true",
                   help="(onnx) the run settings recorded for the controller: no feedback")
    e.add_argument("--feedback-mode", default=run.reading, choices=list(READINGS),
                   help=f"(onnx) the feedback's reading recorded (default {run.reading})")
    e.add_argument("--feedback-gain", type=float, default=law.kp, help="(onnx) its gain g = kp")
    e.add_argument("--feedback-law", default=law.law, choices=list(LAWS), help="(onnx) its law")
    e.add_argument("--ki", type=float, default=law.ki, help="(onnx) integral gain [1/s]")
    e.add_argument("--kd", type=float, default=law.kd, help="(onnx) derivative gain [s]")
    e.add_argument("--timing", default=None, choices=list(TIMINGS),
                   help="(onnx) the upper layer's timing recorded (default: the training's)")
    add_robot_argument(e, help="(onnx) the rig whose URDF joint names the channels carry, for "
                       "a checkpoint that does not record it (default: the checkpoint's)")
    e.set_defaults(func=_cmd_export)

    d = sub.add_parser("demo", help="the whole study for one character")
    add_demo_arguments(d)
    d.set_defaults(func=run_demo)

    from .hierarchy.planned_text import DEFAULT_TEXT_HEIGHT, MIN_TEXT_HEIGHT
    from .writing import ARC_TEXT_HEIGHT, WRITING_LAYOUTS

    w = sub.add_parser("write", help="write a line of text (A-Z, 0-9, spaces) autonomously "
                       "from a planned upper layer, no demonstration of it needed")
    w.add_argument("text", help='the text, e.g. "HELLO 42" (upper case, digits, spaces)')
    w.add_argument("--checkpoint", required=True, help="a run folder or .safetensors")
    w.add_argument("--layout", default="arc", choices=list(WRITING_LAYOUTS),
                   help="arc (default): on the arc about J1's axis through the writing centre, "
                   "each character the centre one turned, written by the lower layer in a "
                   "turned view; line: a straight line along the board's x")
    w.add_argument("--height", type=float, default=None,
                   help=f"cap height [m] (default {ARC_TEXT_HEIGHT:g} on the arc, "
                   f"{DEFAULT_TEXT_HEIGHT:g} on a line; at least {MIN_TEXT_HEIGHT:g}); the "
                   "text must fit the board")
    _add_feedback_arguments(w, run, law)
    w.add_argument("--timing", default=None, choices=list(TIMINGS),
                   help="upper-layer timing at run time (default: the network's training timing)")
    w.add_argument("--seed", type=int, default=0, help="the run's seed (sensor noise, start pose)")
    w.add_argument("--allow-unfinished", action="store_true",
                   help="use a checkpoint of an interrupted training (refused otherwise)")
    w.add_argument("--out", required=True, help="output folder (written whole): drawing.png, "
                   "metrics.json, scene.html")
    w.add_argument("--overwrite", action="store_true")
    w.set_defaults(func=_cmd_write)

    st = sub.add_parser("study", help="a whole study (preset or TOML spec): tasks, tables, report")
    st.add_argument("--preset", default=None, choices=["paper", "smoke"],
                    help="a built-in study (default: paper; not with --spec)")
    st.add_argument("--spec", default=None, help="a TOML study specification (instead of --preset)")
    st.add_argument("--out", default="study", help="output folder (default: study/)")
    st.add_argument("--store", default=None,
                    help="content-addressed store (default: $EFB_PIN_CACHE or the user cache)")
    st.add_argument("--executor", default="local", choices=["local", "ray"])
    st.add_argument("--workers", type=int, default=None, help="processes / Ray CPUs (default: all cores)")
    st.add_argument("--ray-address", default=None, help="an existing Ray cluster (e.g. ray://host:10001)")
    st.add_argument("--dry-run", action="store_true", help="list the tasks, what is done, and the ETA")
    st.add_argument("--quiet", action="store_true", help="no progress bars")
    st.add_argument("--no-train", action="store_true",
                    help="train nothing: evaluate what the store has trained (e.g. while "
                    "trainings run elsewhere); the report lists what is missing")
    st.add_argument("--layers", default=None, metavar="DIR",
                    help="committed lower layers (e.g. docs/results/layers): the store gets "
                    "those it lacks, each checked against this machine's demonstrations, "
                    "before anything runs; with --no-train a committed result is "
                    "re-evaluated without training")
    st.add_argument("--trainings-first", action="store_true",
                    help="start every training before any evaluation (local executor), for "
                    "a run that may be cut short: with --save-layers each trained layer is "
                    "kept as it finishes")
    st.add_argument("--save-layers", default=None, metavar="DIR",
                    help="after the study, copy its trained lower layers into DIR (one "
                    "folder per study cell, what --layers reads)")
    add_robot_argument(st)  # instead of the spec's robot key
    st.add_argument("--precision", default=None, choices=["float32", "bfloat16"],
                    help="the trainings' precision, instead of the spec's (default float32): "
                    "bfloat16 on CPUs with AVX-512 BF16 or AMX; its layers have their own "
                    "store keys")
    st.set_defaults(func=_cmd_study)
    return p


def _sigterm(exc: BaseException) -> bool:
    return getattr(exc, "signum", None) == signal.SIGTERM


def main(argv: list[str] | None = None, *, program: bool = False) -> int:
    """The command line; ``program``: this call is the whole process (:func:`program`), so
    signals stay harmless until it has exited (``stop_on_signals(until_exit=True)``)."""
    args = build_parser().parse_args(argv)
    # every command stops at its loops' next safe point (efb_pin._stop): the study's between
    # tasks (it ends its workers), the others between epochs, demonstrations, trials, ticks
    try:
        with stop_on_signals(until_exit=program):
            return args.func(args)
    except KeyboardInterrupt as exc:
        what = "terminated (SIGTERM)" if _sigterm(exc) else "interrupted"
        hint = getattr(args, "_hint", None)
        try:
            text = hint(args) if hint else ""
        except Exception:  # noqa: BLE001 - the hint must not hide the interruption
            text = ""
        print(f"\nefb-pin: {what}" + (f"; {text}" if text else ""), file=sys.stderr)
        return 143 if _sigterm(exc) else 130
    except EfbPinError as exc:
        print(f"efb-pin: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a vanished folder: the system's own message
        where = f": {exc.filename}" if exc.filename else ""
        print(f"efb-pin: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 1


def program() -> int:
    """The ``efb-pin`` command (and ``python -m efb_pin.cli``): :func:`main` as the process.

    A stopped command (exit 130 or 143) leaves the interpreter at once, after its message:
    what it keeps is written (atomically) by then, and the interpreter's own teardown (the
    final garbage collection of torch's and the study's objects) took 2-3 s on a loaded
    2-core machine, past the 2 s a stop may take."""
    code = main(program=True)
    if code in (130, 143):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    raise SystemExit(program())
