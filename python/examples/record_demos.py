"""Record 10 expert demonstrations through the Gymnasium API and plot one wrench history.

    python examples/record_demos.py [--task connector] [--episodes 10] [--out examples/out]

Each episode is saved as ``demo_NN.npz`` (observations, actions, rewards, the expert's
authority per step) and the first one's 100 Hz F/T history is plotted to ``wrench.png``
(headless, matplotlib's Agg backend). ``--generator`` records with hire-sim's own generator
instead (``hire.record_dataset``, the on-disk format hire-bench trains on) and reads it back
with ``hire.load_dataset``.
"""

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import hire  # noqa: E402


def record_episode(env, seed):
    obs, info = env.reset(seed=seed)
    policy = hire.expert(env)
    steps = {k: [] for k in obs}
    actions, rewards, authority, t = [], [], [], []
    while True:
        action = policy.act(obs)
        for k, v in obs.items():
            steps[k].append(v)
        actions.append(np.concatenate([np.atleast_1d(np.asarray(action[k], dtype=np.float64))
                                       for k in env.action_space.spaces]))
        authority.append(policy.labels()["authority"] == "executor")
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        t.append(info["t"])
        if terminated or truncated or policy.finished:
            break
    ok = all(s["success"] for s in info["stages"].values())
    data = {f"obs_{k}": np.stack(v) for k, v in steps.items()}
    data.update(actions=np.stack(actions), rewards=np.asarray(rewards), t=np.asarray(t),
                executor_authority=np.asarray(authority))
    return ok, data


def plot_wrench(t, wrench, title, path):
    fig, (ax_f, ax_m) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for i, name in enumerate("xyz"):
        ax_f.plot(t, wrench[:, i], label=f"f{name}")
        ax_m.plot(t, wrench[:, 3 + i], label=f"m{name}")
    ax_f.set_ylabel("force (N)")
    ax_m.set_ylabel("moment (N·m)")
    ax_m.set_xlabel("time (s)")
    ax_f.set_title(title)
    ax_f.legend(ncol=3, fontsize=8)
    ax_m.legend(ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="connector", choices=hire.TASKS)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path(__file__).parent / "out")
    p.add_argument("--no-images", action="store_true", help="leave the camera views out")
    p.add_argument("--generator", action="store_true",
                   help="record with hire-sim's generator (hire.record_dataset) instead")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    if args.generator:
        counts = hire.record_dataset(args.out / "dataset", args.task, args.episodes, args.seed,
                                     images=not args.no_images)
        print("stage successes:", counts)
        ep = hire.load_dataset(args.out / "dataset")[0]
        t, wrench = ep["wrench_t"], ep["wrench"]
    else:
        env = hire.make(args.task, images=not args.no_images)
        done = 0
        for i in range(args.episodes):
            ok, data = record_episode(env, args.seed + i)
            np.savez_compressed(args.out / f"demo_{i:02d}.npz", **data)
            done += ok
            print(f"episode {i}: {len(data['t'])} steps, {data['t'][-1]:.2f} s, "
                  f"{'complete' if ok else 'incomplete'}")
        print(f"{done}/{args.episodes} demonstrations completed every stage")
        first = np.load(args.out / "demo_00.npz")
        # The F/T samples of every step (TCP frame), stamped relative to the step's end.
        valid = first["obs_wrench_valid"].astype(bool)
        t_end = np.concatenate([[0.0], first["t"][:-1]])
        t = (t_end[:, None] + first["obs_wrench_t_rel"])[valid]
        wrench = first["obs_wrench"][valid]
    png = args.out / "wrench.png"
    plot_wrench(t, wrench, f"{args.task}: wrench on the tool (TCP frame), episode 0", png)
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
