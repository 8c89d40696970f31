"""The ``scl`` command line (CONTRACT.md §6): parse, call one library function, print.

Usage:
    scl generate --num-scenes 100 --seed 0 --out data/train [--objects 8-10] [--levels 3-3]
                 [--workers 2] [--backend local|ray] [--address A] [--split train|val|test]
                 [--no-initial] [--no-observations] [--family algorithm1|compact|mixed]
    scl train segmenter|classifier --data DIR [--data DIR2] [--val DIR] --out FILE.safetensors
    scl train dependency|mlp-baseline --data DIR [--val DIR] --out FILE.safetensors
                 [--config paper|light] [--residual] [--features perceived|gt] [--device cpu]
    scl evaluate-graph --data DIR [--data DIR2] [--weights FILE] [--features perceived|gt] [--json]
    scl evaluate-perception --data DIR [--weights DIR] [--oracle none|masks|full] [--json]
    scl render --scene target.json --out capture/ [--noise] [--resolution 512]
    scl plan --target T.json|CAPTURE [--initial I.json|CAPTURE] [--planner scl|oracle]
             --out plan.json
    scl run --target T.json [--initial I.json] [--planner scl|oracle] [--robots 1|2]
            [--closed-loop] --out result.json
    scl evaluate --planner scl|oracle --num-scenes N [--objects 8-10] [--levels 3-3] --seed S
                 [--robots 1|2] [--closed-loop] [--workers K] [--backend local|ray]
                 [--address A] [--json] [--out DIR (episodes; resumable)]
    scl demo [--out scl-demo] [--seed 0] [--open-loop] [--objects A-B] [--levels A-B]
             [--robots 1|2] [--family algorithm1|compact|mixed] [--planner scl|oracle]
             [--quiet] [--no-animation]
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from scl.core.arguments import base_seed, float_between, int_between, positive_int
from scl.core.errors import SclError
from scl.core.outputs import Output, OutputError, check_outputs
from scl.scenes.limits import add_range_arguments, range_problem

#: what the renderer makes in reasonable memory (a 16-bit depth image of 2048² is 8 MiB)
MAX_RESOLUTION = 2048
#: the rig centre lies on the table: within this many metres of the world origin
MAX_CENTER_M = 10.0
resolution = int_between(16, MAX_RESOLUTION)
rig_center = float_between(-MAX_CENTER_M, MAX_CENTER_M)


#: what argparse must take as a (negative) number, not an option: argparse's own pattern misses
#: exponents (``-1e-3``) and ``-inf``, and then says "expected one argument"
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\d*\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.I)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``scl <cmd>: error: …``) and exit code 2."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")

    def _get_values(self, action, arg_strings):
        # Python 3.11's argparse drops a "--" given as an option's value (``--lr=--``) and hands
        # the option an empty list instead of refusing it.
        if arg_strings == ["--"] and action.nargs is None and action.option_strings:
            self.error(f"argument {'/'.join(action.option_strings)}: expected a value, got '--'")
        return super()._get_values(action, arg_strings)


def _cmd_generate(args: argparse.Namespace) -> int:
    from scl.data.generate import DatasetSettings, generate_dataset

    settings = DatasetSettings(
        num_scenes=args.num_scenes,
        seed=args.seed,
        split=args.split,
        objects=args.objects,
        levels=args.levels,
        observations=not args.no_observations,
        initial=not args.no_initial,
        resolution=args.resolution,
        colors=args.colors,
        family=args.family,
    )
    summary = generate_dataset(
        Path(args.out),
        settings,
        workers=args.workers,
        progress=not args.quiet,
        backend=args.backend,
        address=args.address,
    )
    print(
        f"{summary.out}: {summary.generated} generated, {summary.skipped_complete} already "
        f"complete, {summary.attempts} attempts ({sum(summary.rejections.values())} rejected: "
        f"{summary.rejections}), {summary.wall_s:.1f} s, {summary.scenes_per_s:.2f} scenes/s "
        f"with {summary.workers} worker(s)"
        + (f" on Ray ({summary.startup_s:.1f} s of it starting)" if args.backend == "ray" else "")
    )
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    import numpy as np

    from scl.core.capture import write_capture
    from scl.core.scene import read_scene
    from scl.sim.camera import DepthNoise, default_rig
    from scl.sim.world import World

    scene = read_scene(args.scene)
    center = (
        tuple(scene.meta.get("staging_center_xy", (0.0, 0.0)))
        if args.center is None
        else args.center
    )
    noise = DepthNoise.default() if args.noise else None
    with World() as world:
        world.spawn_scene(scene)
        obs = world.observe(
            default_rig(center, resolution=args.resolution),
            rng=np.random.default_rng(args.seed),
            noise=noise,
        )
    out = write_capture(obs, args.out, depth_format=args.depth_format, overwrite=args.overwrite)
    print(f"{out}: {len(obs.frames)} cameras, {args.resolution}x{args.resolution}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from scl.demo import run_demo

    weights = Path(args.weights) if args.weights else None
    run_demo(
        Path(args.out),
        seed=args.seed,
        weights=weights,
        closed_loop=not args.open_loop,
        sensors=args.sensors,
        colors=args.colors,
        objects=args.objects,
        levels=args.levels,
        robots=args.robots,
        progress=not args.quiet,
        animation=not args.no_animation,
        family=args.family,
        planner=args.planner,
    )
    return 0


def add_family_argument(parser: argparse.ArgumentParser) -> None:
    """``--family``: which structure generator (``scl.scenes.compact.FAMILIES``)."""
    parser.add_argument(
        "--family",
        choices=("algorithm1", "compact", "mixed"),
        default="algorithm1",
        help="structures: algorithm1 (default; the paper's generator), compact (touching "
        "blocks: rows, walls, pyramids, colonnades, arches, towers, split levels) or mixed "
        "(half and half, by a seeded draw per scene)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="scl", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the Python traceback of an unexpected error"
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    gen = sub.add_parser("generate", help="generate a dataset of stable multi-level structures")
    gen.add_argument("--num-scenes", type=positive_int, required=True)
    gen.add_argument("--seed", type=base_seed, required=True)
    gen.add_argument("--out", required=True, help="dataset folder (created; resumable)")
    add_range_arguments(gen)
    gen.add_argument("--workers", type=positive_int, default=1, help="worker processes")
    from scl.distributed.backends import add_backend_arguments

    add_backend_arguments(gen)
    gen.add_argument(
        "--split",
        choices=("train", "val", "test", "heldout"),
        default="train",
        help="seed stream (streams of one seed never overlap)",
    )
    gen.add_argument("--resolution", type=resolution, default=512, help="camera pixels")
    gen.add_argument(
        "--colors",
        choices=("random", "single", "class"),
        default="random",
        help="block colours: random per block (default), single, or class (one per class)",
    )
    add_family_argument(gen)
    gen.add_argument("--no-initial", action="store_true", help="skip initial layouts")
    gen.add_argument("--no-observations", action="store_true", help="skip camera renders")
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    gen.set_defaults(func=_cmd_generate, outputs={"out": Output("folder")}, resumable=True)

    from scl.evaluation.perception_cli import add_evaluate_parser
    from scl.training.cli import add_train_parser
    from scl.training.dependency_cli import add_evaluate_graph_parser, extend_train_parser

    add_train_parser(sub)
    extend_train_parser(sub.choices["train"])
    add_evaluate_parser(sub)
    add_evaluate_graph_parser(sub)

    from scl.run import add_run_parsers

    add_run_parsers(sub)

    render = sub.add_parser(
        "render", help="render a scene file with the camera rig into a capture folder (§4)"
    )
    render.add_argument("--scene", required=True, help="scene file (scl.scene/1)")
    render.add_argument("--out", required=True, help="capture folder to write")
    render.add_argument("--resolution", type=resolution, default=512)
    render.add_argument(
        "--center",
        type=rig_center,
        nargs=2,
        default=None,
        metavar=("X", "Y"),
        help="rig centre (m); default: the scene's staging centre if it has one, else 0 0",
    )
    render.add_argument("--noise", action="store_true", help="apply the default depth noise")
    render.add_argument("--seed", type=base_seed, default=0, help="noise seed")
    render.add_argument("--depth-format", choices=("png", "npy"), default="png")
    render.add_argument("--overwrite", action="store_true", help="replace camera_* folders")
    render.set_defaults(func=_cmd_render, outputs={"out": Output("folder")})

    demo = sub.add_parser("demo", help="generate a scene and run the pipeline; write a report")
    demo.add_argument("--out", default="scl-demo", help="report folder")
    demo.add_argument("--seed", type=base_seed, default=0)
    demo.add_argument("--weights", help="folder with segmenter/classifier/dependency weights")
    demo.add_argument(
        "--open-loop", action="store_true", help="no re-observation and correction after places"
    )
    add_range_arguments(demo)
    demo.add_argument("--robots", type=int, choices=(1, 2), default=1, help="one arm or two")
    add_family_argument(demo)
    demo.add_argument(
        "--planner",
        choices=("scl", "oracle"),
        default="scl",
        help="scl (the learned method, the default) or oracle (the ground-truth plan)",
    )
    demo.add_argument("--quiet", action="store_true", help="no stage lines on stderr")
    demo.add_argument(
        "--no-animation",
        action="store_true",
        help="skip building.gif (the episode rendered from a camera): a little faster",
    )
    from scl.run import add_sensing_arguments

    add_sensing_arguments(demo)
    demo.set_defaults(func=_cmd_demo, outputs={"out": Output("folder")})
    return parser


def check_before_work(args: argparse.Namespace) -> None:
    """The checks argparse cannot make one option at a time, made before any work starts: the
    ``--objects``/``--levels`` pair against what the generator builds, and every output the
    command declared (:mod:`scl.core.outputs`). Raises :class:`OutputError` (a usage error)."""
    if hasattr(args, "objects") and hasattr(args, "levels"):
        problem = range_problem(args.objects, args.levels)
        if problem is not None:
            raise OutputError(problem)
        if hasattr(args, "family"):
            from scl.scenes.compact import check_family

            try:
                check_family(args.family, args.objects, args.levels)
            except ValueError as exc:
                raise OutputError(f"--family {args.family}: {exc}") from None
    if hasattr(args, "backend"):
        from scl.distributed.backends import backend_problem

        problem = backend_problem(args.backend, args.address)
        if problem is not None:
            raise OutputError(problem)
    check = getattr(args, "check", None)
    if callable(check):
        problem = check(args)
        if problem is not None:
            raise OutputError(problem)
    check_outputs(args)


def _interrupted_message(args: argparse.Namespace) -> str:
    resumable = getattr(args, "resumable", False)
    if callable(resumable):
        resumable = resumable(args)
    if resumable:
        return "interrupted; what is done is saved: rerun the same command to resume"
    return "interrupted; no output was written"


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:  # ^C while the parsers import their modules
        print("scl: interrupted before any work started", file=sys.stderr)
        return 130
    try:
        check_before_work(args)
    except OutputError as exc:
        print(f"scl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    try:
        return int(args.func(args))
    except SclError as exc:
        print(f"scl {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"scl {args.command}: {_interrupted_message(args)}", file=sys.stderr)
        return 130
    except Exception as exc:  # a defect of scl, not of the input: one line unless --debug
        if args.debug:
            raise
        first = str(exc).splitlines()[0] if str(exc) else ""
        print(
            f"scl {args.command}: internal error: {type(exc).__name__}: {first} (rerun with "
            "scl --debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 70  # EX_SOFTWARE


if __name__ == "__main__":
    sys.exit(main())
