"""Headless rollouts: episodes of a task under a policy, in parallel processes, with optional video.

Outputs in ``out_dir``:

* ``episode_<i>.npz``: ``time`` (T+1,) s, ``obs_<key>`` (T+1, ...) each observation, ``actions`` (T, A),
  ``action_names`` (A,), ``rewards`` (T,), ``qpos`` (T+1, nq), ``marker_names`` (M,), ``marker_error``
  (T+1,) m (mean distance to the targets);
* ``episode_<i>.mp4`` with ``video``: the ``camera`` view every ``1 / (fps * control_timestep)`` steps,
  targets drawn as small green spheres;
* ``summary.json``: returns, marker errors, wall time, environment steps per second.

Episode ``i`` is seeded with ``seed + i`` (task random state, hence random starts and random
policies), so results do not depend on the number of workers. Workers are spawned processes
(``multiprocessing`` "spawn" context), each loading the environment once.
"""

from __future__ import annotations

import json
import os
import queue as queue_mod
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from converter.errors import InputError
from converter.outdir import OutputFolder


@dataclass(frozen=True)
class VideoSpec:
    """Video settings: size in pixels (even numbers), frame rate (Hz), camera name.

    Muscle tendons are hidden unless ``tendons``: drawn as capsules they cost ~0.3 s per frame with
    software OpenGL (llvmpipe) on the jaw-hyoid model, against ~45 ms for bones and markers.
    """

    width: int = 320
    height: int = 240
    fps: float = 50.0
    camera: str = "midsagittal"
    tendons: bool = False

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.width % 2 or self.height % 2:
            raise InputError(f"video size must be positive even numbers, not {self.width}x{self.height}")
        if self.fps <= 0:
            raise InputError("video fps must be > 0")


@dataclass(frozen=True)
class RolloutConfig:
    """Everything a worker needs to rebuild the environment and policy (picklable)."""

    model_dir: str
    task: str
    out_dir: str
    policy: str = "zero"
    policy_file: str | None = None
    policy_kwargs: dict = field(default_factory=dict)
    episodes: int = 1
    seed: int = 0
    workers: int = 1
    task_kwargs: dict = field(default_factory=dict)
    environment_kwargs: dict = field(default_factory=dict)
    video: VideoSpec | None = None


# -- one episode ------------------------------------------------------------------------------------
class _VideoRecorder:
    def __init__(self, env, spec: VideoSpec) -> None:
        import mujoco

        self._mujoco = mujoco
        model = env.physics.model.ptr
        try:
            self.renderer = mujoco.Renderer(model, spec.height, spec.width)
        except Exception as exc:  # no GL backend
            raise InputError(f"cannot create an offscreen renderer ({exc}); set MUJOCO_GL=egl or osmesa") from None
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, spec.camera)
        self.camera = spec.camera if cam >= 0 else -1
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = [1, 1, 1, 0, 0, 0]  # hide contact stops and vertex sites
        self.option.sitegroup[:] = [0, 0, 1, 0, 0, 0]  # markers only
        self.option.flags[mujoco.mjtVisFlag.mjVIS_TENDON] = int(spec.tendons)
        self.stride = max(1, int(round(1.0 / (spec.fps * env.control_timestep()))))
        self.fps = 1.0 / (self.stride * env.control_timestep())
        self.frames: list[np.ndarray] = []

    def capture(self, env) -> None:
        mj = self._mujoco
        self.renderer.update_scene(env.physics.data.ptr, camera=self.camera, scene_option=self.option)
        scene = self.renderer.scene
        for p in env.task.target_positions(float(env.physics.data.time)):
            if scene.ngeom >= scene.maxgeom:
                break
            mj.mjv_initGeom(scene.geoms[scene.ngeom], int(mj.mjtGeom.mjGEOM_SPHERE), np.array([1.5e-3, 0, 0]),
                            np.asarray(p, float), np.eye(3).ravel(), np.array([0.1, 0.9, 0.2, 0.8], np.float32))
            scene.ngeom += 1
        self.frames.append(self.renderer.render().copy())

    def write(self, path: Path) -> None:
        import imageio.v2 as imageio

        with imageio.get_writer(path, fps=self.fps, codec="libx264", macro_block_size=1,
                                pixelformat="yuv420p") as w:
            for f in self.frames:
                w.append_data(f)
        self.renderer.close()


def run_episode(env, policy, seed: int, out_dir: str | Path | None = None, index: int = 0,
                video: VideoSpec | None = None, progress=None) -> dict:
    """Run one episode; returns its summary and (with ``out_dir``) writes ``episode_<index>.npz``/``.mp4``.

    ``progress(n)`` is called with the number of steps done since its last call.
    """
    from dm_control.rl.control import PhysicsError

    env.task.reseed(seed)
    t0 = time.perf_counter()
    warnings0 = int(getattr(env.physics, "benign_warnings", 0))
    ts = env.reset()
    policy.reset(env)
    rec = _VideoRecorder(env, video) if video is not None else None
    obs = {k: [np.array(v, copy=True)] for k, v in ts.observation.items()}
    qpos, err = [env.physics.data.qpos.copy()], [env.task.marker_error(env.physics)]
    times = [float(env.physics.data.time)]
    actions, rewards = [], []
    diverged, pending, k = None, 0, 0
    if rec:
        rec.capture(env)
    while not ts.last():
        a = np.asarray(policy(ts), float)
        try:
            ts = env.step(a)
        except PhysicsError as exc:
            diverged = str(exc)
            break
        k += 1
        actions.append(a.copy())
        rewards.append(float(ts.reward))
        for key, v in ts.observation.items():
            obs[key].append(np.array(v, copy=True))
        qpos.append(env.physics.data.qpos.copy())
        times.append(float(env.physics.data.time))
        err.append(env.task.marker_error(env.physics))
        if rec and k % rec.stride == 0:
            rec.capture(env)
        pending += 1
        if progress is not None and pending >= 10:
            progress(pending)
            pending = 0
    if progress is not None and pending:
        progress(pending)
    wall = time.perf_counter() - t0
    if ts.last() and ts.discount == 0.0 and diverged is None:
        diverged = "state not finite"
    result = {"index": index, "seed": seed, "return": float(np.sum(rewards)), "steps": k,
              "mean_marker_error_m": float(np.mean(err[1:])) if k else float(err[0]),
              "final_marker_error_m": float(err[-1]), "wall_s": wall, "diverged": diverged,
              "benign_warnings": int(getattr(env.physics, "benign_warnings", 0)) - warnings0}
    if out_dir is not None:
        out = Path(out_dir)
        arrays = {f"obs_{key}": np.stack(v) for key, v in obs.items()}
        arrays.update(time=np.array(times), qpos=np.stack(qpos), marker_error=np.array(err),
                      actions=np.array(actions).reshape(k, env.task.action_map.size), rewards=np.array(rewards),
                      action_names=np.array(env.task.action_map.names), marker_names=np.array(env.task.marker_names))
        tmp = out / f".episode_{index:04d}.tmp.npz"
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, out / f"episode_{index:04d}.npz")
        if rec:
            path = out / f"episode_{index:04d}.mp4"
            rec.write(path)
            result["video"] = str(path)
            result["video_frames"] = len(rec.frames)
    return result


# -- workers ----------------------------------------------------------------------------------------
_WORKER: dict = {}


def _make(cfg: RolloutConfig):
    from converter.envs import load
    from converter.envs.policies import make_policy

    env = load(cfg.model_dir, cfg.task, cfg.task_kwargs, cfg.environment_kwargs)
    return env, make_policy(cfg.policy, cfg.policy_file, **cfg.policy_kwargs)


def _worker_init(cfg: RolloutConfig, q) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    _WORKER["cfg"], _WORKER["queue"] = cfg, q
    _WORKER["env"], _WORKER["policy"] = _make(cfg)


def _worker_run(i: int) -> dict:
    cfg, q = _WORKER["cfg"], _WORKER["queue"]
    return run_episode(_WORKER["env"], _WORKER["policy"], cfg.seed + i, cfg.out_dir, i, cfg.video, progress=q.put)


def rollout(cfg: RolloutConfig, show_progress: bool = False, out: OutputFolder | None = None,
            force: bool = False) -> dict:
    """Run ``cfg.episodes`` episodes on ``cfg.workers`` processes; writes and returns ``summary.json``.

    Files go to ``out`` (default: ``cfg.out_dir`` as an :class:`~converter.outdir.OutputFolder` of
    ``rollout``, with ``force``), written atomically once every episode is done; the environment and policy are built
    (and so checked) before anything is written.
    """
    if cfg.episodes < 1 or cfg.workers < 1:
        raise InputError("episodes and workers must be >= 1")
    if out is None:
        out = OutputFolder(cfg.out_dir, "rollout", inputs=[cfg.model_dir, cfg.policy_file,
                                                           cfg.task_kwargs.get("trajectory")], force=force)
    os.environ.setdefault("MUJOCO_GL", "egl")  # inherited by the spawned workers
    t0 = time.perf_counter()
    env, policy = _make(cfg)  # validates everything here, with a clear error, before spawning
    with out.writing() as staging:
        results = _episodes(replace(cfg, out_dir=str(staging)), env, policy, show_progress)
        for r in results:
            if "video" in r:
                r["video"] = str(out.final(r["video"]))
        summary = _summary(cfg, env, results, time.perf_counter() - t0)
        (staging / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary


def _episodes(cfg: RolloutConfig, env, policy, show_progress: bool) -> list[dict]:
    """Every episode's result, in order (in this process, or on ``cfg.workers`` spawned ones)."""
    import multiprocessing as mp

    from tqdm import tqdm

    bar = tqdm(total=env.task.episode_steps * cfg.episodes, unit="step", desc=f"{cfg.task} x{cfg.episodes}",
               disable=not show_progress, leave=False, file=sys.stderr)
    workers = min(cfg.workers, cfg.episodes)
    try:
        if workers == 1:
            return [run_episode(env, policy, cfg.seed + i, cfg.out_dir, i, cfg.video, progress=bar.update)
                    for i in range(cfg.episodes)]
        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        with ctx.Pool(workers, initializer=_worker_init, initargs=(cfg, q)) as pool:
            pending = pool.map_async(_worker_run, range(cfg.episodes), chunksize=1)
            while not pending.ready():
                try:
                    bar.update(q.get(timeout=0.1))
                except queue_mod.Empty:
                    pass
            results = pending.get()
            while True:
                try:
                    bar.update(q.get_nowait())
                except queue_mod.Empty:
                    break
        return results
    finally:
        bar.close()


def _summary(cfg: RolloutConfig, env, results: list[dict], wall: float) -> dict:
    """The ``summary.json`` of a rollout."""
    steps, ctrl_dt, phys_dt = env.task.episode_steps, env.control_timestep(), env.physics.timestep()
    workers = min(cfg.workers, cfg.episodes)
    total = sum(r["steps"] for r in results)
    summary = {
        "task": cfg.task, "model": str(Path(cfg.model_dir).resolve()), "policy": cfg.policy,
        "policy_file": cfg.policy_file, "policy_kwargs": cfg.policy_kwargs, "episodes": cfg.episodes, "seed": cfg.seed, "workers": workers,
        "task_kwargs": cfg.task_kwargs, "environment_kwargs": cfg.environment_kwargs,
        "video": asdict(cfg.video) if cfg.video else None,
        "steps_per_episode": steps, "control_timestep_s": ctrl_dt, "physics_timestep_s": phys_dt,
        "returns": [r["return"] for r in results],
        "return_mean": float(np.mean([r["return"] for r in results])),
        "mean_marker_error_m": [r["mean_marker_error_m"] for r in results],
        "final_marker_error_m": [r["final_marker_error_m"] for r in results],
        "diverged": sum(r["diverged"] is not None for r in results),
        "wall_s": wall, "env_steps": total,
        "steps_per_second": total / wall if wall > 0 else None,
        "steps_per_second_per_worker": total / max(sum(r["wall_s"] for r in results), 1e-12),
        "episode_results": results,
    }
    return summary
