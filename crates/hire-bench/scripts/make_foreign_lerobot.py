"""Write a small LeRobot v3.0 dataset with LeRobot's own writer (as a Flexiv recording would
be), to check `hire-bench import-lerobot --mapping` on data hire did not write. Not run in CI.

    /tmp/lerobot-venv/bin/python crates/hire-bench/scripts/make_foreign_lerobot.py /tmp/foreign
    hire-bench import-lerobot /tmp/foreign --mapping crates/hire-bench/scripts/flexiv_mapping.toml --dest /tmp/foreign-native
"""
import numpy as np, shutil, sys
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root = sys.argv[1]
shutil.rmtree(root, ignore_errors=True)
features = {
    "observation.state": {"dtype": "float32", "shape": (8,), "names": ["x","y","z","qx","qy","qz","qw","gripper"]},
    "action": {"dtype": "float32", "shape": (8,), "names": ["x","y","z","qx","qy","qz","qw","gripper"]},
    "observation.wrench": {"dtype": "float32", "shape": (6,), "names": ["fx","fy","fz","mx","my","mz"]},
    "observation.images.wrist": {"dtype": "image", "shape": (64, 64, 3), "names": ["height","width","channels"]},
}
ds = LeRobotDataset.create("flexiv/press", fps=20, root=root, features=features, use_videos=False, robot_type="flexiv-rizon4")
rng = np.random.default_rng(0)
for ep in range(2):
    for i in range(60):
        t = i / 20
        z = 0.2 - 0.05 * min(t, 1.5)
        fz = -8.0 if 1.0 <= t < 2.2 else 0.0
        st = np.array([0.4, 0.0, z, 0, 0, 0, 1, 1.0], np.float32)
        act = np.array([0.4, 0.0, z - 0.005, 0, 0, 0, 1, 1.0], np.float32)
        w = np.array([0, 0, fz, 0, 0, 0], np.float32) + rng.normal(0, 0.02, 6).astype(np.float32)
        img = np.full((64, 64, 3), 40 + 3 * i, np.uint8)
        ds.add_frame({"observation.state": st, "action": act, "observation.wrench": w,
                      "observation.images.wrist": img, "task": "press the button"})
    ds.save_episode()
if hasattr(ds, "finalize"):
    ds.finalize()
print("written", root, ds.meta.total_episodes, ds.meta.total_frames)
