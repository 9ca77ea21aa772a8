"""CI check: an `export_robomimic.py` file reads back with h5py in robomimic's layout and holds
what its episodes hold, with Sirius's labels; with `--lerobot DIR`, its labels equal those
the app's LeRobot export wrote for the same episodes (two implementations, one contract).

    python3 tests/python/check_robomimic.py FILE.hdf5 [--lerobot DIR]
"""

import argparse
import json
import os
import sys

import h5py
import numpy as np
import pyarrow.parquet as pq

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                "examples", "python"))
from read_episode import read_episode  # noqa: E402

LOW_DIM = ["robot0_joint_pos", "robot0_joint_vel", "robot0_eef_pos", "robot0_eef_quat",
           "robot0_gripper_width"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file")
    parser.add_argument("--lerobot", help="a LeRobot export of the same episodes, in order")
    args = parser.parse_args()
    lerobot = None
    if args.lerobot:
        files = sorted(os.path.join(d, f) for d, _, fs in os.walk(os.path.join(args.lerobot, "data"))
                       for f in fs)
        lerobot = [pq.read_table(f).to_pandas() for f in files]
        lerobot = lerobot[0] if len(lerobot) == 1 else __import__("pandas").concat(lerobot)

    with h5py.File(args.file, "r") as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert "env_name" in env_args and "env_kwargs" in env_args, env_args
        demos = sorted(data.keys(), key=lambda k: int(k.split("_")[1]))
        masks = [n.decode() for k in ("train", "valid") for n in f["mask"][k][()]]
        assert sorted(masks) == sorted(demos), (masks, demos)
        total = 0
        interventions = 0
        for i, name in enumerate(demos):
            demo = data[name]
            episode = read_episode(demo.attrs["source_file"])
            n = len(episode["step"])
            total += n
            assert demo.attrs["num_samples"] == n, (name, demo.attrs["num_samples"], n)
            assert demo.attrs["episode_id"] == episode["episode"]["episode_id"]
            np.testing.assert_array_equal(demo["actions"][()], episode["action"])
            np.testing.assert_array_equal(demo["rewards"][()], episode["reward"])
            np.testing.assert_array_equal(demo["dones"][()], episode["done"].astype(np.int64))
            np.testing.assert_array_equal(demo["states"][()], episode["obs_state"])
            for key in LOW_DIM:
                assert demo["obs"][key].shape[0] == n and demo["next_obs"][key].shape[0] == n, key
            np.testing.assert_array_equal(demo["obs/robot0_eef_pos"][1:], demo["next_obs/robot0_eef_pos"][:-1])
            # Sirius's labels, against the episode's own step classes and drivers.
            modes, labels = demo["action_modes"][()], demo["intv_labels"][()]
            human = np.array([s == "human" for s in episode["action_source"]])
            failure = np.array([c == "failure" for c in episode["label"]])
            if episode["episode"]["protocol"] in ("demo", "vbt"):
                assert (modes == -1).all(), name
            else:
                np.testing.assert_array_equal(modes == 1, human)
                np.testing.assert_array_equal(labels == -10, failure)
            interventions += int(human.sum())
            if lerobot is not None:
                rows = lerobot[lerobot["episode_index"] == i]
                np.testing.assert_array_equal(rows["action_mode"].to_numpy(), modes)
                np.testing.assert_array_equal(rows["intv_label"].to_numpy(), labels)
            for camera in env_args["env_kwargs"]["cameras"]:
                images = demo["obs"][f"{camera}_image"]
                assert images.dtype == np.uint8 and images.ndim == 4 and images.shape[0] == n
                recorded = read_episode(demo.attrs["source_file"], camera=camera)
                for k, step in enumerate(recorded["image_steps"]):
                    if step < n:
                        np.testing.assert_array_equal(images[step], recorded["images"][k])
        assert data.attrs["total"] == total
    print(f"{args.file}: robomimic, {len(demos)} demos, {total} steps, "
          f"{interventions} intervention steps: ok")


if __name__ == "__main__":
    main()
