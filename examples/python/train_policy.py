"""Train a behaviour-cloning policy from Tandem episodes, the way a researcher's own trainer
would, and hand it back as an ONNX model with its manifest (docs/policy-format.md).

It reads the MCAP episodes with PyPI packages only (through read_episode.py), keeps the steps
an expert drove (plain demos' executed actions; VBT's recover and succeed phases; the human's
corrections in the DAgger protocols; DAgger labelling's human labels; never a policy-driven
step as its own label), builds each step's input as the app does (the `obs_state` the
policy saw, i.e. the previous step's, and the task's objects from the tool, from /tf, with
which way the cube faces from it),
standardises inputs and actions, fits a scikit-learn MLPRegressor, exports it to ONNX
(skl2onnx: input `features` float32 [batch, n], output `actions` [batch, 9]) and writes
NAME.policy.json beside NAME.onnx:

    pip install mcap mcap-protobuf-support numpy scikit-learn skl2onnx onnx
    python3 examples/python/train_policy.py datasets/demo --out models/bc.policy.json
    tandem eval --policy models/bc.policy.json --task lift --episodes 20
"""

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from read_episode import TASK_OBJECTS, TASK_YAW_SYMMETRY, heading, read_episode  # noqa: E402
from train_monitor import feature_names  # noqa: E402

ACTION = ["vx", "vy", "vz", "wx", "wy", "wz", "gripper", "v", "w"]
OFFSET_SCALE_M = 0.05  # tandem_policy::fit::OFFSET_SCALE_M
OFFSET_MAX_UNITS = 10.0  # tandem_policy::fit::OFFSET_MAX_UNITS
TOOL_START = 8  # obs_state holds the tool's position 8 entries before its end (13 for a base)


def tcp(obs, mobile):
    """The tool's position in each row of obs_state."""
    end = obs.shape[1] - (5 if mobile else 0)
    at = end - TOOL_START
    return obs[:, at : at + 3]


def previous(rows):
    """Each step's value before the step (the first step's own stands in for the reset's)."""
    return np.concatenate([rows[:1], rows[:-1]])


def inputs(episode):
    """Each step's input as the policy saw it: the state before the step (the reset state
    for step 0 is unknown to the file; the first step's own state stands in), the objects'
    offsets from the tool and, where the task reads it, the sine and cosine of an object's
    symmetry times its heading less the tool's (the app's `cube_yaw_sin`, `cube_yaw_cos`)."""
    obs = episode["obs_state"]
    before = previous(obs)
    width = obs.shape[1]
    mobile = width >= 13 and (width - 8) % 2 == 1
    at = width - (5 if mobile else 0) - TOOL_START
    tool_heading = heading(*(before[:, at + 3 + k] for k in range(4)))
    task = episode["episode"]["task"]
    columns = []
    for name, symmetry in zip(TASK_OBJECTS.get(task, []), TASK_YAW_SYMMETRY.get(task, [])):
        positions = episode["objects"][name]
        if len(positions) != len(obs):
            return None
        columns.append(previous(positions) - tcp(before, mobile))
        if symmetry > 0:
            turn = symmetry * (previous(episode["object_headings"][name]) - tool_heading)
            columns.append(np.stack([np.sin(turn), np.cos(turn)], axis=1))
    return np.concatenate([before] + columns, axis=1)


def object_columns(objects, symmetry):
    """The names of the objects' columns, and which of them are offsets from the tool."""
    names, offsets = [], []
    for name, n in zip(objects, symmetry):
        names += [f"{name}_{axis}" for axis in ("dx", "dy", "dz")]
        offsets += [True] * 3
        if n > 0:
            names += [f"{name}_yaw_sin", f"{name}_yaw_cos"]
            offsets += [False] * 2
    return names, np.array(offsets, dtype=bool)


def expert_rows(episode):
    """The steps an expert drove or labelled, and their actions."""
    protocol = episode["episode"]["protocol"]
    n = len(episode["step"])
    if protocol == "dagger_label":
        labels = episode["human_action"]
        keep = ~np.isnan(labels).any(axis=1)
        return keep, labels
    if protocol == "vbt":
        keep = np.array([p in ("recover", "succeed") for p in episode["phase"]])
        return keep, episode["action"]
    if protocol in ("hg_dagger", "robot_gated"):
        return episode["intervention"].copy(), episode["action"]
    return np.ones(n, dtype=bool), episode["action"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", nargs="+", help="folders of Tandem episodes (*.mcap)")
    parser.add_argument("--out", required=True, help="the manifest to write, NAME.policy.json")
    parser.add_argument("--successes-only", action="store_true",
                        help="learn only from episodes that succeeded")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if not args.out.endswith(".policy.json"):
        sys.exit(f"{args.out}: a policy manifest is named NAME.policy.json")

    from sklearn.neural_network import MLPRegressor
    from skl2onnx import convert_sklearn
    from skl2onnx.common.data_types import FloatTensorType

    files = sorted(
        os.path.join(d, f) for d in args.datasets for f in os.listdir(d) if f.endswith(".mcap")
    )
    if not files:
        sys.exit(f"{', '.join(args.datasets)}: no episodes")
    episodes = [read_episode(f) for f in files]
    robots = {(e["episode"]["robot"], e["episode"]["task"]) for e in episodes}
    if len(robots) != 1:
        sys.exit(f"episodes of several robots or tasks {sorted(robots)}")
    (robot, task), = robots
    xs, ys, frames = [], [], set()
    for e in episodes:
        if args.successes_only and e["outcome"]["termination"] != "success":
            continue
        x = inputs(e)
        if x is None:
            continue
        keep, actions = expert_rows(e)
        xs.append(x[keep])
        ys.append(actions[keep])
        frames.update(f for f, k in zip(e["command_frame"], keep) if k and f)
    x = np.concatenate(xs).astype(np.float32) if xs else np.zeros((0, 0), np.float32)
    y = np.concatenate(ys).astype(np.float32) if ys else np.zeros((0, 9), np.float32)
    if len(x) == 0:
        sys.exit(f"{', '.join(args.datasets)}: no step an expert drove or labelled to learn from")
    if len(frames) > 1:
        sys.exit(f"the expert steps command in several frames {sorted(frames)}: one policy "
                 "outputs twists in one frame")
    frame = frames.pop() if frames else "base"
    x_mean, x_std = x.mean(axis=0), x.std(axis=0)
    x_std[x_std < 1e-6] = 1.0
    # The objects' offsets from the tool (the last columns) are read about zero in units as
    # fine as 5 cm (the farthest reading at most 10), as `tandem policy fit` reads them: the
    # expert's decisions near an object turn on millimetres, lost at the scale of the reach.
    objects = TASK_OBJECTS.get(task, [])
    symmetry = TASK_YAW_SYMMETRY.get(task, [])
    object_names, is_offset = object_columns(objects, symmetry)
    obs_width = x.shape[1] - len(object_names)
    if objects:
        offsets = np.concatenate([np.zeros(obs_width, dtype=bool), is_offset])
        farthest = np.abs(x[:, offsets]).max(axis=0)
        x_mean[offsets] = 0.0
        x_std[offsets] = np.minimum(
            x_std[offsets], np.maximum(OFFSET_SCALE_M, farthest / OFFSET_MAX_UNITS))
    y_mean, y_std = y.mean(axis=0), y.std(axis=0)
    y_std[y_std < 1e-6] = 1.0

    model = MLPRegressor(hidden_layer_sizes=(128, 128), max_iter=400, random_state=args.seed,
                         early_stopping=False)
    model.fit((x - x_mean) / x_std, (y - y_mean) / y_std)
    r2 = float(model.score((x - x_mean) / x_std, (y - y_mean) / y_std))

    width = x.shape[1]
    onnx_model = convert_sklearn(
        model,
        initial_types=[("features", FloatTensorType([None, width]))],
        final_types=[("actions", FloatTensorType([None, len(ACTION)]))],
        target_opset=13,
    )
    name = os.path.basename(args.out)[: -len(".policy.json")]
    folder = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, f"{name}.onnx"), "wb") as f:
        f.write(onnx_model.SerializeToString())
    names = feature_names(obs_width) + object_names
    manifest = {
        "format_version": 1,
        "features": {
            "source": "obs_state+objects" if objects else "obs_state",
            "names": names,
            "objects": objects,
            **({"yaw_symmetry": symmetry} if any(n > 0 for n in symmetry) else {}),
            "robot": robot,
            "task": task,
            "mean": [float(v) for v in x_mean],
            "std": [float(v) for v in x_std],
        },
        "history": 1,
        "actions": {
            "layout": "twist",
            "frame": frame,
            "horizon": 1,
            "schedule": {"replan_steps": 1},
            "mean": [float(v) for v in y_mean],
            "std": [float(v) for v in y_std],
        },
        "control_hz": int(episodes[0]["episode"]["control_hz"]),
        "model": {"onnx": {"file": f"{name}.onnx"}},
        "provenance": {
            "datasets": args.datasets,
            "episodes": len(episodes),
            "parameters": {"seed": args.seed, "model": "sklearn MLPRegressor (128, 128)",
                           "successes_only": args.successes_only},
            "figures": {"training_r2": r2, "training_steps": float(len(y))},
            "trainer": "examples/python/train_policy.py",
        },
    }
    with open(args.out, "w") as f:
        json.dump(manifest, f, indent=2)
        f.write("\n")
    print(f"trained a policy on {len(y)} expert steps of {len(episodes)} episodes, "
          f"R^2 {r2:.3f} -> {args.out} and {name}.onnx")


if __name__ == "__main__":
    main()
