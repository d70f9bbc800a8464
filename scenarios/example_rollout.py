"""Start here: load a task environment, run a policy, save a video. Copy this file and edit it.

Run (the model folder comes from ``frankmj export-mjcf``; the library from ``$FRANKMJ_ARTISYNTH_DIR``
or the download cache)::

    frankmj export-mjcf --template jaw_hyoid --out jh
    MUJOCO_GL=egl python scenarios/example_rollout.py jh --out example

The model folder is the first argument, else ``$FRANKMJ_MODEL_DIR``. It runs the ``posture`` task
(reach the end posture of scenarios/vowel_a.toml) twice: with zero activations, then with a
hand-written feedback policy on two jaw-opening muscle groups, prints the returns and writes
``example/feedback.mp4`` (a new folder, or one this script wrote before: see converter.outdir). For many episodes in parallel use
``frankmj rollout MODEL_DIR --task posture --episodes 8 --workers 2 --out DIR --video`` instead.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless OpenGL; must be set before mujoco is imported

import numpy as np  # noqa: E402

from converter import envs  # noqa: E402
from converter.envs.policies import ZeroPolicy  # noqa: E402
from converter.envs.rollout import VideoSpec, run_episode  # noqa: E402
from converter.outdir import OutputFolder  # noqa: E402


class JawOpenerFeedback:
    """A toy policy: drive the jaw openers in proportion to how far the lower incisor is above its target.

    Any object with ``reset(env)`` and ``__call__(time_step) -> action`` is a policy.
    """

    def __init__(self, gain: float = 40.0) -> None:
        self.gain = gain  # activation per metre of incisor error

    def reset(self, env) -> None:
        names = env.task.action_map.names  # one action per exciter group (controls="exciters")
        self.openers = [names.index(n) for n in ("bi_ad", "bi_pd") if n in names]
        self.incisor = env.task.marker_names.index("lowerincisor")
        self.size = env.action_spec().shape[0]

    def __call__(self, time_step) -> np.ndarray:
        obs = time_step.observation  # markers, targets, next_targets (M, 3) m; jaw_pose; muscle_*; time
        too_high = obs["markers"][self.incisor, 2] - obs["next_targets"][self.incisor, 2]  # m, +z is up
        action = np.zeros(self.size)
        action[self.openers] = np.clip(self.gain * too_high, 0.0, 1.0)  # activations live in [0, 1]
        return action


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model_dir", nargs="?", default=os.environ.get("FRANKMJ_MODEL_DIR"),
                        help="model folder written by frankmj export-mjcf (default $FRANKMJ_MODEL_DIR)")
    parser.add_argument("--out", default="frankmj-example", help="output folder (default ./frankmj-example)")
    args = parser.parse_args()
    if not args.model_dir:
        parser.error("give the model folder (or set FRANKMJ_MODEL_DIR)")
    output = OutputFolder(args.out, "example-rollout", inputs=[args.model_dir])

    # 1. The environment: a dm_control Environment. task_kwargs choose the action space and seed;
    #    environment_kwargs the episode length and time steps (s).
    env = envs.load(args.model_dir, "posture",
                    task_kwargs={"controls": "exciters", "bilateral": True, "random": 0},
                    environment_kwargs={"time_limit": 0.4, "n_sub_steps": 1})
    print("actions:", env.task.action_map.names)
    print("observations:", {k: v.shape for k, v in env.observation_spec().items()})

    # 2. The plain dm_env loop, by hand: reset, then step until the last time step.
    ts, total = env.reset(), 0.0
    zero = ZeroPolicy()
    zero.reset(env)
    while not ts.last():
        ts = env.step(zero(ts))
        total += ts.reward
    print(f"zero policy: return {total:.2f}, final marker error {env.task.marker_error(env.physics) * 1e3:.2f} mm")

    # 3. The same with run_episode, which also records the episode (npz) and a video (mp4).
    with output.writing() as staging:
        result = run_episode(env, JawOpenerFeedback(), seed=0, out_dir=staging, index=0,
                             video=VideoSpec(width=320, height=240, fps=25, camera="midsagittal"))
        os.replace(result["video"], staging / "feedback.mp4")
    out = output.path
    print(f"feedback policy: return {result['return']:.2f}, final marker error "
          f"{result['final_marker_error_m'] * 1e3:.2f} mm; wrote {out / 'feedback.mp4'}, {out / 'episode_0000.npz'}")


if __name__ == "__main__":
    main()
