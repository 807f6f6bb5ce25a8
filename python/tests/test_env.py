"""The Gymnasium environments: Gymnasium's own checker, determinism, observation shapes and
units, overlays and errors."""

import threading

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hire

TASKS = hire.TASKS


@pytest.mark.parametrize("task", TASKS)
def test_gymnasium_env_checker_passes(task):
    env = hire.make(task, render_mode="rgb_array")
    # Gymnasium's own test suite: spaces, reset/step signatures and return types, seeding
    # (same seed, same first observation), render output.
    check_env(env, skip_render_check=False)


def test_registered_with_gymnasium():
    import gymnasium

    env = gymnasium.make("hire/Connector-v0", images=False, socket_x=[0.002, 0.002])
    obs, info = env.reset(seed=0)
    assert env.unwrapped.task == "connector" and "wrist" not in obs
    obs, r, te, tr, info = env.step(env.unwrapped.hold_action())
    assert info["t"] == pytest.approx(hire.CONTROL_DT)


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_same_episode_other_seed_another(task):
    def rollout(seed, n=40):
        env = hire.make(task)
        env.action_space.seed(123)
        obs, info = env.reset(seed=seed)
        out = [obs]
        for _ in range(n):
            a = env.action_space.sample()
            a["hold"] = 0
            a["max_vel"] = a["max_vel"] * 0.2
            obs, r, te, tr, info = env.step(a)
            out.append(obs)
            if te or tr:
                break
        return out

    a, b, c = rollout(5), rollout(5), rollout(6)
    assert len(a) == len(b)
    for oa, ob in zip(a, b):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=f"{task}: key {k}")
    first_diff = any(not np.array_equal(a[0][k], c[0][k]) for k in a[0])
    assert first_diff, f"{task}: seeds 5 and 6 start identically"


@pytest.mark.parametrize("task", TASKS)
def test_observation_shapes_dtypes_and_units(task):
    env = hire.make(task)
    obs, info = env.reset(seed=1)
    views = {"connector": ["wrist"]}.get(task, ["global", "wrist"])
    for v in views:
        img = obs[v]
        assert img.shape == (48, 48, 2) and img.dtype == np.float32
        depth, inten = img[..., 0], img[..., 1]
        assert np.all(depth > 0.0) and np.all(depth <= env._core.camera_far + 0.05)  # m
        assert np.all((inten >= 0.0) & (inten <= 1.0))
    assert ("global" in obs) == (task != "connector"), "the connector task observes the wrist only"
    q = obs["tcp_pose"][3:]
    assert obs["tcp_pose"].shape == (7,) and abs(np.linalg.norm(q) - 1.0) < 1e-9
    np.testing.assert_allclose(obs["tcp_pose"], env._core.home, atol=1e-3)
    assert 0.0 <= obs["gripper"][0] <= 1.0
    # 20 ms steps: two 100 Hz F/T samples each, stamped within the step (s, ≤ 0).
    k = 2
    assert obs["wrench"].shape == (k, 6) and obs["history_wrench"].shape == (500, 6)
    hold = env.hold_action()
    poses, twists = [], []
    for _ in range(30):
        obs, *_ = env.step(hold)
        assert obs["wrench_valid"].tolist() == [1, 1]
        t = obs["wrench_t_rel"]
        assert np.all((t <= 0.0) & (t > -0.02)) and t[0] < t[1]
        # Free space at rest: only sensor noise (0.05 N, 0.003 N·m) and a slow drift.
        assert np.linalg.norm(obs["wrench"][:, :3], axis=1).max() < 0.5
        poses.append(obs["tcp_pose"][:3].copy())
        twists.append(obs["tcp_twist"].copy())
    # The ISR's window: 500 bins of 40 ms ending now, each stamped with its kept sample's time
    # (s before now) inside the bin, all valid (free-space padding before the start).
    tr = obs["history_t_rel"]
    i = np.arange(500)
    assert np.all(tr > -(500 - i) * 0.04 - 1e-9) and np.all(tr <= -(499 - i) * 0.04 + 1e-9)
    assert obs["history_valid"].all()
    # The newest bin holds one of the step's samples (peak-preserving pooling keeps samples).
    assert any(np.allclose(obs["history_wrench"][-1], w) for w in obs["wrench"])
    # Move 2 cm along world x: the twist (world frame, m/s) matches the pose's finite differences.
    target = obs["tcp_pose"].copy()
    target[0] += 0.02
    a = env.hold_action()
    a.update(pose_target=target, hold=0)
    poses, twists = [obs["tcp_pose"][:3].copy()], [obs["tcp_twist"].copy()]
    for _ in range(25):
        obs, *_ = env.step(a)
        poses.append(obs["tcp_pose"][:3].copy())
        twists.append(obs["tcp_twist"].copy())
    p, tw = np.array(poses), np.array(twists)
    fd = np.diff(p, axis=0) / hire.CONTROL_DT
    mid = 0.5 * (tw[1:, :3] + tw[:-1, :3])
    assert np.abs(fd - mid).max() < 0.02, "twist is not the pose's rate in m/s, world frame"
    assert abs(p[-1, 0] - p[0, 0] - 0.02) < 0.003
    assert np.abs(tw[:, :3]).max() <= env.limits["max_twist"][0] + 0.05


def test_latch_press_reads_in_newtons_with_the_documented_signs():
    # The expert presses 3 N on the plate: the sensor (TCP frame, tool z pointing down at the
    # work) reads the environment's push on the tool, i.e. +3 N world-up.
    env = hire.make("latch", images=False)
    obs, info = env.reset(seed=2)
    pol = hire.expert(env)
    up = []
    for _ in range(int(8.0 / hire.CONTROL_DT)):
        a = pol.act(obs)
        obs, r, te, tr, info = env.step(a)
        lab = pol.labels()
        if lab["authority"] == "executor" and info["stage"] == "end-stop":
            q = obs["tcp_pose"][3:]
            rot = _quat_matrix(q)
            f_world = (rot @ obs["wrench"][:, :3].T).T
            up.extend(f_world[:, 2])
        if te or tr:
            break
    assert len(up) > 50, "the expert never pressed on the plate"
    assert 1.5 < np.median(up) < 4.5, np.median(up)


def _quat_matrix(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def test_info_has_stages_metrics_and_aliased_decision_labels():
    env = hire.make("latch", images=False)
    obs, info = env.reset(seed=0)
    assert list(info["stages"]) == ["contact", "end-stop", "return"]
    assert "latch.final_angle_deg" in info["metrics"]  # NaN (undefined) metrics are left out
    assert info["instruction"].startswith("press the latch")
    pol = hire.expert(env)
    labels, rewards = set(), 0.0
    while True:
        obs, r, te, tr, info = env.step(pol.act(obs))
        rewards += r
        d = info["decision"]
        if d is not None:
            assert d["name"] == "latch.start-vs-end-stop"
            assert d["classes"] == ["press-and-turn", "return-home"]
            assert d["prototypes"].shape == (2, 4)
            labels.add(d["label_name"])
        if te or tr:
            break
    assert te and not tr and rewards == 3.0, info["stages"]
    assert all(s["success"] and s["t"] > 0 for s in info["stages"].values())
    # The hover before pressing and the hover after the end-stop are both marked.
    assert labels == {"press-and-turn", "return-home"}
    with pytest.raises(hire.HireError, match="reset"):
        env.step(env.hold_action())


def test_overlays_change_the_scene_and_bad_keys_name_the_key():
    base = hire.make("latch", images=False)
    shifted = hire.make("latch", images=False, pivot_x=[0.03, 0.03], pivot_y=[0.0, 0.0])
    r0 = hire.run_expert_episode("latch", 4, overlay={"pivot_x": [0.03, 0.03]})
    assert r0["success"]
    # The expert follows the overlaid pivot: its first contact is 3 cm further along +x.
    def contact_x(env):
        obs, _ = env.reset(seed=4)
        pol = hire.expert(env)
        while True:
            obs, r, te, tr, info = env.step(pol.act(obs))
            if info["stages"]["contact"]["success"]:
                return obs["tcp_pose"][0]
    assert contact_x(shifted) - contact_x(base) > 0.01
    with pytest.raises(hire.HireError, match="pivot_xx"):
        hire.make("latch", pivot_xx=0.01)
    with pytest.raises(hire.HireError, match="latch.arm_length"):
        hire.make("latch", arm_length=0.2)
    with pytest.raises(hire.HireError, match="socket_x"):
        hire.make("latch", socket_x=0.0)  # a connector key on the latch
    with pytest.raises(hire.HireError, match="unknown task `door`"):
        hire.make("door")
    env = hire.make("connector", images=False, socket_x=[0.004, 0.004], socket_yaw_deg=[3, 5])
    env.reset(seed=0)


def test_bad_actions_raise_or_hold():
    env = hire.make("connector", images=False)
    env.reset(seed=0)
    a = env.hold_action()
    with pytest.raises(hire.HireError, match="wrench_target"):
        env.step({**a, "wrench_target": np.zeros(5)})
    with pytest.raises(hire.HireError, match="missing key `hold`"):
        env.step({k: v for k, v in a.items() if k != "hold"})
    with pytest.raises(hire.HireError, match="unknown key `force`"):
        env.step({**a, "force": 1.0})
    # A non-finite command is a safe hold (the TCP stays), not motion.
    p0 = env.step(a)[0]["tcp_pose"]
    bad = {**a, "hold": 0, "pose_target": np.full(7, np.nan)}
    for _ in range(10):
        obs, *_ = env.step(bad)
    np.testing.assert_allclose(obs["tcp_pose"], p0, atol=1e-4)


def test_steps_release_the_gil_and_threads_stay_deterministic():
    envs = [hire.make("transparent", images=False) for _ in range(2)]
    out = [None, None]

    def run(i):
        env = envs[i]
        obs, _ = env.reset(seed=9)
        pol = hire.expert(env)
        for _ in range(150):
            obs, *_ = env.step(pol.act(obs))
        out[i] = obs["tcp_pose"]

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    np.testing.assert_array_equal(out[0], out[1])


def test_gymnasium_vector_env_batches_observations():
    import gymnasium

    envs = gymnasium.vector.SyncVectorEnv([lambda: hire.make("connector", images=False)] * 2)
    obs, info = envs.reset(seed=[0, 1])
    assert obs["history_wrench"].shape == (2, 500, 6) and obs["wrench"].shape == (2, 2, 6)
    hold = envs.envs[0].unwrapped.hold_action()
    actions = {k: np.stack([np.asarray(v)] * 2) for k, v in hold.items()}
    obs, r, te, tr, info = envs.step(actions)
    assert r.shape == (2,) and not te.any()


def test_render_is_an_rgb_array():
    env = hire.make("connector", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.shape == (192, 384, 3) and img.max() > 0
