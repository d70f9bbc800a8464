"""``frankmj rollout``: headless episodes of a task environment under a policy."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from converter.errors import InputError
from converter.cli_options import add_out_options


def _json_dict(text: str | None, what: str) -> dict:
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{what}: not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise InputError(f"{what}: expected a JSON object")
    return value


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--video-size must look like 320x240, not {text!r}") from None
    return w, h


def cmd_rollout(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from converter.envs import TASKS
    from converter.envs.rollout import RolloutConfig, VideoSpec, rollout

    if args.task not in TASKS:
        raise InputError(f"unknown task {args.task!r}; tasks: {', '.join(TASKS)}")
    policy, policy_file = args.policy[0], None
    if policy == "open-loop":
        if len(args.policy) != 2:
            raise InputError("--policy open-loop needs one action file: --policy open-loop FILE")
        policy_file = args.policy[1]
    elif len(args.policy) != 1:
        raise InputError(f"--policy {policy} takes no file")
    task_kwargs = _json_dict(args.task_kwargs, "--task-kwargs")
    if args.trajectory:
        task_kwargs["trajectory"] = args.trajectory
    for key in ("controls", "bilateral"):
        if getattr(args, key) is not None:
            task_kwargs[key] = getattr(args, key)
    env_kwargs = _json_dict(args.env_kwargs, "--env-kwargs")
    for key in ("time_limit", "n_sub_steps", "physics_timestep"):
        if getattr(args, key) is not None:
            env_kwargs[key] = getattr(args, key)
    video = None
    if args.video:
        w, h = _size(args.video_size)
        video = VideoSpec(w, h, args.video_fps, args.camera, args.video_tendons)
    cfg = RolloutConfig(model_dir=args.model_dir, task=args.task, out_dir=args.out, policy=policy,
                        policy_file=policy_file, policy_kwargs=_json_dict(args.policy_kwargs, "--policy-kwargs"), episodes=args.episodes, seed=args.seed, workers=args.workers,
                        task_kwargs=task_kwargs, environment_kwargs=env_kwargs, video=video)
    from converter.progress import wanted

    summary = rollout(cfg, show_progress=wanted(args.json), force=args.force)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        errs = [e * 1e3 for e in summary["final_marker_error_m"]]
        print(f"{args.task} / {policy}: {summary['episodes']} episodes x {summary['steps_per_episode']} steps, "
              f"return {summary['return_mean']:.3f} (mean), final marker error "
              f"{min(errs):.2f}-{max(errs):.2f} mm; {summary['steps_per_second']:.0f} steps/s "
              f"on {summary['workers']} worker(s), {summary['wall_s']:.1f} s")
        if summary["diverged"]:
            print(f"  {summary['diverged']} episode(s) diverged (see summary.json)")
        print(f"  wrote {Path(args.out).resolve()}/episode_*.npz" + (", episode_*.mp4" if video else "") + ", summary.json")
    return 0 if not summary["diverged"] else 1


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rollout", help="run episodes of a task environment headless (dm_control)")
    p.add_argument("model_dir", metavar="MODEL_DIR", help="model folder written by export-mjcf")
    p.add_argument("--task", required=True, help="posture, track or protrude")
    p.add_argument("--policy", nargs="+", default=["zero"], metavar="POLICY",
                   help="zero (default), random, open-loop FILE (.npz: time, actions[, action_names]), or inverse")
    p.add_argument("--policy-kwargs", help='policy options as JSON: random {"scale": 0.3}; inverse: '
                   'converter.inverse TrackingConfig fields, e.g. {"wa": 0.01}')
    p.add_argument("--episodes", type=int, default=1, help="number of episodes (default 1)")
    p.add_argument("--seed", type=int, default=0,
                   help="episode i uses seed + i (default 0) for the task's random state: it draws the random "
                        "policy's activations and, with --task-kwargs '{\"random_start\": A}' (A > 0, posture), "
                        "the random start; the zero, open-loop and inverse policies from a fixed start are "
                        "deterministic, so there the seed changes nothing")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    add_out_options(p)
    p.add_argument("--trajectory", help="track: marker trajectory .npz (names, time, positions)")
    p.add_argument("--controls", choices=("muscles", "exciters"), default=None, help="action space (default muscles)")
    p.add_argument("--bilateral", action="store_true", default=None, help="one action per left/right pair")
    p.add_argument("--time-limit", type=float, help="episode length, s (default the task's)")
    p.add_argument("--n-sub-steps", type=int, help="physics steps per control step (default 1)")
    p.add_argument("--physics-timestep", type=float, help="physics time step, s (default the model's)")
    p.add_argument("--task-kwargs", help="more task options as a JSON object")
    p.add_argument("--env-kwargs", help="more environment options as a JSON object")
    p.add_argument("--video", action="store_true", help="write episode_<i>.mp4 (offscreen; MUJOCO_GL=egl)")
    p.add_argument("--video-size", default="320x240", help="WIDTHxHEIGHT, even numbers (default 320x240)")
    p.add_argument("--video-fps", type=float, default=50.0, help="frames per second of simulated time (default 50)")
    p.add_argument("--video-tendons", action="store_true", help="draw the muscle tendons (slow in software GL)")
    p.add_argument("--camera", default="midsagittal", help="camera name (default midsagittal)")
    p.add_argument("--json", action="store_true", help="print summary.json (and no progress bar)")
    p.set_defaults(func=cmd_rollout)
