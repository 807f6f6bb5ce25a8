"""Steps per second of one task through the Python API vs the same env stepped in Rust.

    python examples/steps_per_second.py [--task latch] [--steps 1000] [--no-images]

Both loops run the same build of ``hire._hire`` on one thread: hold actions, every
observation built (camera views, ISR window); the Rust loop (``HireEnv.steps_per_second_rust``)
skips only the conversion to NumPy and Python's own overhead. Each loop runs three times,
interleaved; the best of each is printed.
"""

import argparse
import time

import hire


def python_loop(env, n, seed):
    env.reset(seed=seed)
    hold = None
    start = time.perf_counter()
    for _ in range(n):
        hold = env.hold_action()
        obs, r, te, tr, info = env.step(hold)
        if te or tr:
            env.reset(seed=seed)
    return n / (time.perf_counter() - start)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="latch", choices=hire.TASKS)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--no-images", action="store_true")
    args = p.parse_args()
    env = hire.make(args.task, images=not args.no_images)
    py, rs = [], []
    for _ in range(3):
        py.append(python_loop(env, args.steps, 0))
        rs.append(env.steps_per_second_rust(args.steps, 0))
    sim_s = args.steps * hire.CONTROL_DT
    print(f"{args.task} ({'no images' if args.no_images else 'with images'}), "
          f"{args.steps} steps = {sim_s:.0f} simulated s:")
    print(f"  Python API: {max(py):8.1f} steps/s ({max(py) * hire.CONTROL_DT:5.1f}x real time)")
    print(f"  Rust:       {max(rs):8.1f} steps/s ({max(rs) * hire.CONTROL_DT:5.1f}x real time)")
    print(f"  Python / Rust: {max(py) / max(rs):.2f}")


if __name__ == "__main__":
    main()
