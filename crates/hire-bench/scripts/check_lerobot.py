"""Load a dataset written by `hire-bench export-lerobot` with the LeRobot Python package.

Not run in CI. Usage (a local virtualenv):
    python3 -m venv /tmp/lerobot-venv && /tmp/lerobot-venv/bin/pip install lerobot
    /tmp/lerobot-venv/bin/python crates/hire-bench/scripts/check_lerobot.py <dataset root>
It builds `LeRobotDataset(repo_id, root=...)`, prints the first frame's tensors, the stats and
task table, asks for `delta_timestamps` windows, and draws one DataLoader batch.
"""
import sys, json, warnings
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
import lerobot
root = sys.argv[1]
print("lerobot", lerobot.__version__ if hasattr(lerobot, "__version__") else "?")
ds = LeRobotDataset("hire/latch", root=root)
print("len", len(ds), "episodes", ds.num_episodes, "fps", ds.fps)
print("features", list(ds.features))
print("camera_keys", ds.meta.camera_keys)
item = ds[0]
for k, v in item.items():
    if isinstance(v, torch.Tensor):
        print(" ", k, tuple(v.shape), v.dtype, (v.flatten()[:4].tolist() if v.numel() else []))
    else:
        print(" ", k, repr(v)[:80])
last = ds[len(ds) - 1]
print("last episode_index", last["episode_index"].item(), "frame_index", last["frame_index"].item(), "task", last["task"])
print("stats keys", sorted(ds.meta.stats.keys()))
print("wrench stats mean", ds.meta.stats["observation.wrench"]["mean"])
print("episodes meta", ds.meta.episodes.column_names)
print("tasks", ds.meta.tasks)
# delta timestamps (a history of wrench frames) as LeRobot policies ask for
ds2 = LeRobotDataset("hire/latch", root=root, delta_timestamps={"observation.wrench": [-0.4, -0.2, 0.0], "action": [0.0, 0.2, 0.4]})
it = ds2[10]
print("delta wrench", tuple(it["observation.wrench"].shape), "action", tuple(it["action"].shape), "pad", it.get("observation.wrench_is_pad"))
dl = torch.utils.data.DataLoader(ds, batch_size=8, shuffle=True)
b = next(iter(dl))
print("batch", {k: tuple(v.shape) for k, v in b.items() if isinstance(v, torch.Tensor)})
