"""The scripted experts through the Python API complete the tasks at the rate of hire-sim's own
1 kHz expert loop (the Rust reference, with hire-bench's arbiter and controller) on the same
seeds, in the same simulated time."""

import numpy as np
import pytest

import hire

SEEDS = range(6)


def python_episode(task, seed, images=False, **expert):
    env = hire.make(task, images=images)
    obs, info = env.reset(seed=seed)
    pol = hire.expert(env, **expert)
    steps = 0
    while True:
        action = pol.act(obs)
        assert env.action_space.contains(action)
        obs, r, te, tr, info = env.step(action)
        steps += 1
        assert env.observation_space.contains(obs)
        if te or tr or pol.finished:
            break
    ok = all(s["success"] for s in info["stages"].values())
    return ok, info, steps


@pytest.mark.parametrize("task", hire.TASKS)
def test_expert_completes_the_task_at_the_rust_rate(task):
    py, rust, durations = [], [], []
    for seed in SEEDS:
        ok, info, steps = python_episode(task, seed)
        ref = hire.run_expert_episode(task, seed)
        py.append(ok)
        rust.append(ref["success"])
        if ok and ref["success"]:
            durations.append((info["t"], ref["duration_s"]))
    n = len(SEEDS)
    print(f"{task}: Python API {sum(py)}/{n}, Rust expert loop {sum(rust)}/{n}")
    # At most one episode of the seed set fewer than the Rust loop.
    assert sum(py) >= sum(rust) - 1, (py, rust)
    assert sum(py) >= n // 2, py
    # Where both complete, they take the same simulated time (the same script, run at 50 Hz
    # actions instead of 1 kHz commands): within 0.5 s of episodes 7–20 s long.
    assert durations
    for t_py, t_rust in durations:
        assert abs(t_py - t_rust) < 0.5, durations


def test_expert_acts_on_full_observations_and_labels_its_chunks():
    env = hire.make("transparent")
    obs, info = env.reset(seed=3)
    pol = hire.expert(env, recovery_prob=0.0)
    a = pol.act(obs)
    assert env.action_space.contains(a)
    lab = pol.labels()
    assert lab["authority"] == "reasoner"
    assert lab["chunk"]["poses"].shape == (10, 7) and lab["chunk"]["dt"] == pytest.approx(0.1)
    saw_executor = False
    while True:
        obs, r, te, tr, info = env.step(pol.act(obs))
        lab = pol.labels()
        if lab["authority"] == "executor":
            saw_executor = True
            assert lab["chunk"] is None and lab["hybrid"]["wrench_target"].shape == (6,)
        if te or tr or pol.finished:
            break
    assert saw_executor and all(s["success"] for s in info["stages"].values())
    with pytest.raises(hire.HireError, match="noise"):
        hire.expert(env, nois=1.0)


def test_expert_through_the_selection_hybrid_controller():
    ok, info, _ = python_episode("latch", 0, controller="selection-hybrid")
    assert ok, info["stages"]
    with pytest.raises(hire.HireError, match="selection-hybrid"):
        hire.expert(hire.make("latch", images=False), controller="pid")


def test_expert_notices_a_reset():
    env = hire.make("connector", images=False)
    pol = hire.expert(env)
    results = []
    for seed in (0, 3):
        obs, _ = env.reset(seed=seed)
        while True:
            obs, r, te, tr, info = env.step(pol.act(obs))
            if te or tr or pol.finished:
                break
        results.append((all(s["success"] for s in info["stages"].values()), info["t"]))
    fresh = [python_episode("connector", s)[1]["t"] for s in (0, 3)]
    np.testing.assert_allclose([t for _, t in results], fresh)
