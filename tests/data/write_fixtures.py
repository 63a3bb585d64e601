#!/usr/bin/python3
"""Writes HDF5 files with h5py for test_data: one in robomimic's real layout and one per kind of bad input.

Usage: write_fixtures.py DIR   (writes DIR/robomimic.hdf5, DIR/minari*.hdf5 and DIR/bad_<case>.hdf5)

The values follow a formula the C++ test recomputes: actions[t, a] = 100 * demo + t + a / 10.
"""
import json
import os
import sys

try:
    import h5py
    import numpy as np
except ImportError as e:
    sys.stderr.write("write_fixtures.py: %s (install Debian's python3-h5py)\n" % e)
    sys.exit(3)

H, W = 6, 8  # image height and width


def actions(demo, steps, dim=7):
    t = np.arange(steps, dtype=np.float64)[:, None]
    a = np.arange(dim, dtype=np.float64)[None, :]
    return 100.0 * demo + t + a / 10.0


def write_demo(group, demo, steps, with_next_obs=True):
    """A demo as robomimic's dataset_states_to_obs.py writes it."""
    group.attrs["num_samples"] = steps
    group.attrs["model_file"] = "<mujoco model='demo_%d'/>" % demo
    group.create_dataset("actions", data=actions(demo, steps))
    group.create_dataset("rewards", data=np.linspace(0.0, 1.0, steps))
    dones = np.zeros(steps, dtype=np.int64)
    dones[-1] = 1
    group.create_dataset("dones", data=dones)
    group.create_dataset("states", data=np.arange(steps * 5, dtype=np.float64).reshape(steps, 5) + 0.123456789012)
    for prefix in ["obs"] + (["next_obs"] if with_next_obs else []):
        obs = group.create_group(prefix)
        image = (np.arange(steps * H * W * 3) % 251).astype(np.uint8).reshape(steps, H, W, 3)
        obs.create_dataset("agentview_image", data=image, compression="gzip", chunks=(1, H, W, 3))
        obs.create_dataset("robot0_eef_pos", data=np.full((steps, 3), 0.5 + demo, dtype=np.float64))
        obs.create_dataset("object", data=np.ones((steps, 10), dtype=np.float32))
        obs.create_dataset("gripper_width", data=np.arange(steps, dtype=np.float64))  # rank 1
    group.create_dataset("interventions", data=np.arange(steps, dtype=np.int64) % 2)  # a per-step array


def write_robomimic(path):
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        env_meta = {"env_name": "Lift", "type": 1, "env_kwargs": {"has_renderer": False, "control_freq": 20}}
        data.attrs["env_args"] = json.dumps(env_meta, indent=4)
        data.attrs["count"] = 7
        data.attrs["ratio"] = 0.25
        data.attrs["flag"] = True
        data.attrs["note"] = "made by h5py"
        data.attrs["sizes"] = np.array([1, 2, 3], dtype=np.int32)
        steps = {0: 3, 1: 4, 2: 5, 9: 6, 10: 7}
        total = 0
        for demo in [10, 2, 0, 9, 1]:  # creation order is not the order robomimic sorts by
            write_demo(data.create_group("demo_%d" % demo), demo, steps[demo])
            total += steps[demo]
        data.attrs["total"] = total
        mask = f.create_group("mask")
        mask.create_dataset("train", data=np.array([b"demo_0", b"demo_1", b"demo_2"], dtype="S8"))
        mask.create_dataset("valid", data=np.array([b"demo_9", b"demo_10"], dtype="S8"))


def write_minari(path, plain=False):
    """Episodes as Minari's HDF5 storage keeps them: observations and infos one row longer than
    actions (the reset's row first); numpy bools, which h5py stores as an HDF5 enum."""
    with h5py.File(path, "w") as f:
        f.attrs["env_spec"] = json.dumps({"id": "drawer-open-v2", "entry_point": "x:y", "max_episode_steps": 200})
        f.attrs["dataset_id"] = "drawer-open/teleop-v0"
        f.attrs["total_episodes"] = 3
        for episode, steps in [(10, 4), (0, 3), (1, 5)]:  # creation order is not episode order
            g = f.create_group("episode_%d" % episode)
            g.attrs["id"] = episode
            g.attrs["total_steps"] = steps
            g.create_dataset("actions", data=actions(episode, steps, dim=4).astype(np.float32))
            g.create_dataset("rewards", data=np.arange(steps, dtype=np.float64) / 10.0)
            terminations = np.zeros(steps, dtype=bool)
            truncations = np.zeros(steps, dtype=bool)
            (terminations if episode == 0 else truncations)[-1] = True
            g.create_dataset("terminations", data=terminations)
            g.create_dataset("truncations", data=truncations)
            state = np.arange((steps + 1) * 5, dtype=np.float64).reshape(steps + 1, 5) + 1000 * episode
            if plain:
                g.create_dataset("observations", data=state)
            else:
                obs = g.create_group("observations")
                # frame t's every pixel is t + 10 * episode: the reader must keep frames 0..T-1
                pixels = np.zeros((steps + 1, H, W, 3), dtype=np.uint8) + (np.arange(steps + 1) + 10 * episode)[:, None, None, None].astype(np.uint8)
                obs.create_dataset("pixels", data=pixels)
                obs.create_dataset("state", data=state)
            infos = g.create_group("infos")
            success = np.zeros(steps + 1, dtype=bool)
            success[-1] = episode != 1
            infos.create_dataset("success", data=success)
            infos.create_dataset("progress", data=np.arange(steps + 1, dtype=np.float64) / steps)
            infos.create_dataset("note", data=np.array([b"x"] * (steps + 1)))  # not a number: not read
    return path


def write_bad(directory):
    """One file per malformed case; demo_3 is the bad one (demo_0 is fine)."""

    def make(case, edit):
        path = os.path.join(directory, "bad_%s.hdf5" % case)
        with h5py.File(path, "w") as f:
            data = f.create_group("data")
            data.attrs["env_args"] = json.dumps({"env_name": "Lift"})
            write_demo(data.create_group("demo_0"), 0, 4)
            bad = data.create_group("demo_3")
            write_demo(bad, 3, 4, with_next_obs=False)
            edit(bad)

    def replace(group, name, value):
        del group[name]
        group.create_dataset(name, data=value)

    with h5py.File(os.path.join(directory, "bad_no_data.hdf5"), "w") as f:
        f.create_group("demos")
    make("no_actions", lambda g: g.__delitem__("actions"))
    make("empty", lambda g: (replace(g, "actions", np.zeros((0, 7))), g.attrs.__setitem__("num_samples", 0)))
    make("short_rewards", lambda g: replace(g, "rewards", np.zeros(3)))
    make("image_float", lambda g: replace(g["obs"], "agentview_image", np.zeros((4, H, W, 3), dtype=np.float32)))
    make("image_rgba", lambda g: replace(g["obs"], "agentview_image", np.zeros((4, H, W, 4), dtype=np.uint8)))
    make("image_rank3", lambda g: replace(g["obs"], "agentview_image", np.zeros((4, H, W), dtype=np.uint8)))
    make("nan_action", lambda g: replace(g, "actions", np.where(actions(3, 4) == 302.5, np.nan, actions(3, 4))))
    make("inf_state", lambda g: replace(g, "states", np.full((4, 5), np.inf)))
    make("num_samples", lambda g: g.attrs.__setitem__("num_samples", 5))
    # A small file that declares 120 GB of frames (chunks are allocated only when written).
    make("huge_image", lambda g: (g["obs"].__delitem__("agentview_image"),
                                  g["obs"].create_dataset("agentview_image", shape=(4, 100000, 100000, 3),
                                                          dtype=np.uint8, chunks=(1, 64, 64, 3))))


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: write_fixtures.py DIR")
    write_robomimic(os.path.join(sys.argv[1], "robomimic.hdf5"))
    write_minari(os.path.join(sys.argv[1], "minari.hdf5"))
    write_minari(os.path.join(sys.argv[1], "minari_plain.hdf5"), plain=True)
    with h5py.File(write_minari(os.path.join(sys.argv[1], "bad_minari.hdf5")), "a") as f:
        del f["episode_1/observations/state"]
        f["episode_1/observations"].create_dataset("state", data=np.zeros((5, 5)))  # T rows, not T + 1
    write_bad(sys.argv[1])


if __name__ == "__main__":
    main()
