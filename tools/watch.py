#!/usr/bin/env python3
"""Watch a trained actor: its average return over evaluation episodes, or one episode rendered to a GIF.

    python tools/watch.py --out results/runs/td3_seed0                               # 10 evaluation episodes
    python tools/watch.py --out results/runs/td3_seed0 --video results/ant_td3.gif   # one episode, rendered

It reads `<out>/models/<policy>_<env>_<seed>_actor.pth` (or --load_model's file) and evaluates it exactly
as td3_ant.py's evaluations do (td3_ant.evaluate: deterministic actor, a fresh env seeded seed + 100), so
with the run's numerics and threads (its record's: portable-v2 runs on Intel and AMD CPUs with AVX2 and FMA,
native ones on the run's CPU model) the average equals the run's evaluation of those weights. A portable-v1
run is refused (the td3_ant.py of commit records.PORTABLE_V1_COMMIT runs those numerics). Bad input: one
line on stderr, exit 2.
"""

import argparse
import os
import sys

from records import PORTABLE_V1_COMMIT, read_record

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
import torch  # noqa: E402

import td3_ant  # noqa: E402
from td3_ant import UsageError, config_parser, error_line  # noqa: E402

WATCHED = {  # td3_ant.Config's flags that watch.py takes, with their help here (None: Config's own)
    "out": "the run's folder (its models/ are read; default: .)",
    "env": None,
    "seed": "the run's seed: evaluation envs are seeded seed + 100 (default: 0)",
    "policy": "the run's --policy (default: TD3)",
    "load_model": "an actor file or its prefix, instead of the run's",
    "eval_episodes": "episodes to average (default: 10)",
    "precision": "as the run trained (default: its run record's)",
    "numerics": "as the run trained (default: its run record's)",
}


def build_parser() -> argparse.ArgumentParser:
    parser = config_parser(__doc__.split("\n\n")[0], "watch.py", WATCHED)
    parser.add_argument("--video", default="", help="render one episode to this .gif instead")
    parser.add_argument("--video_steps", type=int, default=1000, help="with --video: at most this many steps")
    parser.add_argument(
        "--video_every",
        type=int,
        default=3,
        help="with --video: keep every Nth step's frame (shown for N steps' time)",
    )
    return parser


def run_config(actor: str) -> dict:
    """The config of the actor's run, from the run record beside its models/ folder
    (<run>/results/<name>.json); {} without one."""
    name = os.path.basename(actor).removesuffix("_actor.pth")
    record = read_record(
        os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(actor))), "results", name)
    )
    return (record or {}).get("config", {})


def run_precision(actor: str) -> str:
    """The --precision the actor's run trained with; fp32 without a record."""
    return run_config(actor).get("precision", "fp32")


def run_numerics(config: dict) -> str:
    """The --numerics of the run of `config` (`run_config`), as its record names it; native (each library's
    own kernels: no claim) without a record."""
    numerics = config.get("numerics", "native")
    if numerics not in ("portable-v2", "native"):
        raise UsageError(
            f"the run has --numerics {numerics}, which this td3_ant.py does not run; "
            f"the td3_ant.py of commit {PORTABLE_V1_COMMIT} does"
        )
    return numerics


def load_actor(path: str, obs_dim: int, act_dim: int) -> dict[str, torch.Tensor]:
    """The actor's parameters by nn.Linear name, in fp32; its hidden sizes are the file's."""
    if not os.path.isfile(path):
        raise UsageError(f"no actor file {path}")
    try:
        tensors = td3_ant.load_file(path)
    except ValueError as e:
        raise UsageError(str(e)) from None
    names = [f"{layer}.{kind}" for layer in td3_ant.ACTOR for kind in ("weight", "bias")]
    if not isinstance(tensors, dict) or sorted(tensors) != sorted(names):
        raise UsageError(f"{path} does not hold an actor's parameters ({', '.join(names)})")
    first, _, last = (tuple(tensors[layer + ".weight"].shape) for layer in td3_ant.ACTOR)
    if first[1] != obs_dim or last[0] != act_dim:
        raise UsageError(
            f"{path}: its actor takes {first[1]} inputs and gives {last[0]}; this env has {obs_dim} and {act_dim}"
        )
    shapes = {k: tuple(tensors[k].shape) for k in names}
    flat = torch.cat([tensors[k].float().reshape(-1) for k in names])
    try:  # the layers must chain: one forward pass on a zero state
        td3_ant.actor_forward(td3_ant.views(flat, shapes), torch.zeros(1, obs_dim), *torch.ones(2, act_dim))
    except (RuntimeError, IndexError) as e:
        raise UsageError(f"{path}: its layers do not fit together ({error_line(e)})") from None
    return td3_ant.views(flat, shapes)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    given = {k: v for k, v in vars(args).items() if k in WATCHED}
    try:
        cfg = td3_ant.Config(**given)  # Config's checks: a seed in range, a positive --eval_episodes, ...
        paths = td3_ant.RunPaths(cfg)
        if args.video and not args.video.endswith(".gif"):
            raise UsageError(f"--video must name a .gif file, got {args.video!r}")
        if args.video and not os.path.isdir(os.path.dirname(os.path.abspath(args.video))):
            raise UsageError(f"--video: the folder of {args.video} does not exist")
        if args.video_steps < 1:
            raise UsageError(f"--video_steps must be positive, got {args.video_steps}")
        if not 1 <= args.video_every <= 100:
            raise UsageError(f"--video_every must be 1 to 100, got {args.video_every}")
        obs_dim, act_dim, _, _ = td3_ant.env_dims(cfg.env)
        actor = (cfg.load_model.removesuffix("_actor.pth") or paths.model_prefix) + "_actor.pth"
        params = load_actor(actor, obs_dim, act_dim)
        config = run_config(actor)  # {} without a record
        numerics = cfg.numerics if "numerics" in given else run_numerics(config)  # cfg's: "portable" as v2
        td3_ant.restart_with_numerics(numerics, command_line=argv is None)  # may start this process again
    except UsageError as e:
        sys.stderr.write(f"watch.py: error: {e}\n")
        return 2
    td3_ant.configure_torch(config.get("threads", 1))  # the run evaluates in its process, at its threads
    precision = given.get("precision") or run_precision(actor)
    if not args.video:
        avg = td3_ant.evaluate_policy(params, cfg.env, cfg.seed, cfg.eval_episodes, precision)
        print(f"Average Reward over the Evaluation Step: {avg:.6f} ({cfg.eval_episodes} episodes)")
        return 0
    frames, taken, step_ms = [], 0, 0.0

    def draw(env, steps: int) -> bool:  # before each step: keep every Nth frame, stop at the limit
        nonlocal taken, step_ms
        step_ms = 1000 / env.metadata.get("render_fps", 60)  # the env's pace: the GIF plays in real time
        if steps >= args.video_steps:
            return True
        if steps % args.video_every == 0:
            frames.append(env.render())
        taken += 1  # the step is taken
        return False

    ret = td3_ant.evaluate_policy(params, cfg.env, cfg.seed, 1, precision, on_step=draw)
    from PIL import Image

    first, *rest = (Image.fromarray(f) for f in frames)
    shown = round(args.video_every * step_ms, -1)  # ms per frame: GIFs count in hundredths of a second
    gif = dict(format="GIF", save_all=True, append_images=rest, duration=shown, loop=0)
    try:
        td3_ant.atomic_write(args.video, lambda f: first.save(f, **gif))
    except OSError as e:
        sys.stderr.write(f"watch.py: error: cannot write {args.video} ({e})\n")
        return 1
    print(
        f"Return of the rendered episode: {ret:.6f} over {taken} steps (at most {args.video_steps}, video {args.video})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
