"""Export Tandem episodes to a robomimic HDF5 file, with Sirius's intervention labels, so that
robomimic's trainer and Sirius's (seed 001) read a Tandem dataset unchanged.

Needs the PyPI packages of `read_episode.py` and `h5py`:

    pip install mcap mcap-protobuf-support numpy h5py
    python3 examples/python/export_robomimic.py datasets/hg-dagger -o hg-dagger.hdf5
    python3 examples/python/export_robomimic.py DIR_OR_FILES... -o out.hdf5 --outcome success

The layout (robomimic's, https://robomimic.github.io/docs/datasets/overview.html):

    data                     attrs: total (steps), env_args (JSON)
      demo_<i>               attrs: num_samples, and Tandem's episode_id, protocol, success,
                             seed, source_file
        actions     (N, 9)   float32: the executed command [vx vy vz wx wy wz gripper v w]
        rewards     (N,)     float32
        dones       (N,)     int64: 1 on the last step
        states      (N, S)   float32: obs_state (Tandem replays from the seed, not a state)
        action_modes (N,)    int64: Sirius's -1 demo, 0 robot, 1 human
        intv_labels (N,)     int64: action_modes, -10 on the pre-intervention window (the
                             steps the episode's labels class `failure`)
        obs/<key>, next_obs/<key>
                             robot0_joint_pos, robot0_joint_vel, robot0_eef_pos,
                             robot0_eef_quat (xyzw), robot0_gripper_width, robot0_base (mobile:
                             x, y, yaw, v, w), object (the task's objects' positions, world),
                             <camera>_image (N, H, W, 3) uint8; next_obs is the step after's
                             (the last step's repeated)
    mask/train, mask/valid   demo names (bytes), a `--valid-fraction` split by episode

A step's image is the camera's image of that step, or the latest earlier one where the
camera has none. The file is written as FILE.partial and renamed when complete.
"""

import argparse
import glob
import json
import os
import sys

import h5py
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from read_episode import read_episode  # noqa: E402

DEMO, ROBOT, HUMAN, PRE_INTERVENTION = -1, 0, 1, -10
TOOL_ENTRIES, BASE_ENTRIES = 8, 5


def sirius_labels(episode):
    """Sirius's action_modes and intv_labels of an episode's steps."""
    demo = episode["episode"]["protocol"] in ("demo", "vbt")
    modes = np.array(
        [DEMO if demo else (HUMAN if s == "human" else ROBOT) for s in episode["action_source"]],
        dtype=np.int64,
    )
    failure = np.array([c == "failure" for c in episode["label"]], dtype=bool)
    return modes, np.where(failure, PRE_INTERVENTION, modes)


def split_state(state):
    """obs_state's parts under robomimic-style names (docs/episode-format.md's layout)."""
    width = state.shape[1]
    mobile = width >= TOOL_ENTRIES + BASE_ENTRIES and (width - TOOL_ENTRIES) % 2 == 1
    joints = (width - TOOL_ENTRIES - (BASE_ENTRIES if mobile else 0)) // 2
    tool = 2 * joints
    parts = {
        "robot0_joint_pos": state[:, :joints],
        "robot0_joint_vel": state[:, joints:tool],
        "robot0_eef_pos": state[:, tool:tool + 3],
        "robot0_eef_quat": state[:, tool + 3:tool + 7],
        "robot0_gripper_width": state[:, tool + 7:tool + 8],
    }
    if mobile:
        parts["robot0_base"] = state[:, tool + 8:tool + 13]
    return parts


def frames_per_step(images, image_steps, n):
    """One image per step: the step's own, or the latest earlier one (the first before it)."""
    if len(images) == 0:
        return None
    order = np.argsort(image_steps, kind="stable")
    steps, images = image_steps[order], images[order]
    at = np.searchsorted(steps, np.arange(n), side="right") - 1
    return images[np.clip(at, 0, len(images) - 1)]


def episode_files(inputs):
    files = []
    for path in inputs:
        if os.path.isdir(path):
            found = sorted(glob.glob(os.path.join(path, "*.mcap")))
            if not found:
                sys.exit(f"{path}: no episodes (*.mcap) in this folder")
            files.extend(found)
        else:
            files.append(path)
    return files


def write_demo(group, path, episode, cameras):
    n = len(episode["step"])
    modes, labels = sirius_labels(episode)
    group.attrs["num_samples"] = n
    group.attrs["episode_id"] = episode["episode"]["episode_id"]
    group.attrs["protocol"] = episode["episode"]["protocol"]
    group.attrs["success"] = episode["outcome"]["success"] == "true"
    group.attrs["seed"] = int(episode["episode"]["seed"])
    group.attrs["source_file"] = os.path.abspath(path)
    group.create_dataset("actions", data=episode["action"])
    group.create_dataset("rewards", data=episode["reward"])
    group.create_dataset("dones", data=episode["done"].astype(np.int64))
    group.create_dataset("states", data=episode["obs_state"])
    group.create_dataset("action_modes", data=modes)
    group.create_dataset("intv_labels", data=labels)
    obs = split_state(episode["obs_state"])
    objects = [episode["objects"][name] for name in sorted(episode["objects"])]
    if objects and all(len(o) == n for o in objects):
        obs["object"] = np.concatenate(objects, axis=1)
    for camera in cameras:
        recorded = read_episode(path, camera=camera)
        frames = frames_per_step(recorded["images"], recorded["image_steps"], n)
        if frames is None:
            sys.exit(f"{path}: camera `{camera}` has no image")
        obs[f"{camera}_image"] = frames
    following = np.minimum(np.arange(n) + 1, n - 1)
    for key, values in obs.items():
        image = values.ndim == 4
        options = {"compression": "gzip", "compression_opts": 4} if image else {}
        group.create_dataset(f"obs/{key}", data=values, **options)
        group.create_dataset(f"next_obs/{key}", data=values[following], **options)
    return n


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inputs", nargs="+", help="dataset folders or episode files")
    parser.add_argument("-o", "--out", required=True, help="the HDF5 file to write")
    parser.add_argument("--outcome", choices=["success", "any"], default="any")
    parser.add_argument("--protocol", help="only episodes of this protocol (hg-dagger, vbt, ...)")
    parser.add_argument("--no-images", action="store_true", help="low-dimensional observations only")
    parser.add_argument("--valid-fraction", type=float, default=0.1,
                        help="share of the episodes in mask/valid (the last ones)")
    args = parser.parse_args()
    if os.path.exists(args.out):
        sys.exit(f"{args.out} exists: choose a new file (an export never overwrites one)")

    selected = []
    for path in episode_files(args.inputs):
        episode = read_episode(path)
        if args.outcome == "success" and episode["outcome"]["success"] != "true":
            continue
        if args.protocol and episode["episode"]["protocol"] != args.protocol.replace("-", "_"):
            continue
        selected.append((path, episode))
    if not selected:
        sys.exit("no episode to export: the filters left none")
    first = selected[0][1]["episode"]
    for path, episode in selected[1:]:
        for key in ("robot", "task", "control_hz", "cameras"):
            if episode["episode"][key] != first[key]:
                sys.exit(f"{path}: its {key} is {episode['episode'][key]}, the first episode's "
                         f"{first[key]}: export them separately")
    cameras = [] if args.no_images else json.loads(first["cameras"])

    partial = args.out + ".partial"
    total = 0
    names = []
    with h5py.File(partial, "w") as f:
        data = f.create_group("data")
        for i, (path, episode) in enumerate(selected):
            name = f"demo_{i}"
            total += write_demo(data.create_group(name), path, episode, cameras)
            names.append(name)
            print(f"\r{i + 1}/{len(selected)} episodes", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps({
            "env_name": first["task"],
            "type": "tandem",
            "env_kwargs": {
                "task": first["task"],
                "robot": first["robot"],
                "control_hz": int(first["control_hz"]),
                "cameras": cameras,
                "instruction": first.get("instruction", ""),
                "app_version": first.get("app_version", ""),
            },
        })
        valid = int(round(len(names) * args.valid_fraction)) if len(names) > 1 else 0
        f.create_dataset("mask/train", data=np.array(names[:len(names) - valid], dtype="S"))
        f.create_dataset("mask/valid", data=np.array(names[len(names) - valid:], dtype="S"))
    os.replace(partial, args.out)
    print(f"wrote {args.out}: {len(names)} demos, {total} steps, cameras {cameras}")


if __name__ == "__main__":
    main()
