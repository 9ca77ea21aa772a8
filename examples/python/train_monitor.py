"""Train a runtime monitor from Tandem episodes, the way a researcher's own trainer would,
and hand it back to the app as an ONNX model with its manifest.

It reads the MCAP episodes with PyPI packages only (through read_episode.py), computes BCVA's
returns with the time distance, G(s_j) = gamma^(n-1-j) * r (r = +1 for a success, -1 for a
failure or timeout; aborted and interrupted episodes have no label to learn from; a VBT
episode's deliberate failure and the policy's drive up to a takeover count as failures of
their own), standardises
obs_state by the training set's statistics, fits a small MLP value regressor (scikit-learn),
exports it to ONNX (skl2onnx: input `features` float32 [batch, n], output `value`), and writes
NAME.monitor.json next to NAME.onnx under the contract of docs/monitor-format.md:

    pip install mcap mcap-protobuf-support numpy scikit-learn skl2onnx onnx
    python3 examples/python/train_monitor.py datasets/hg --out models/value.monitor.json
    tandem monitor eval datasets/held-out --monitor models/value.monitor.json
"""

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from read_episode import read_episode  # noqa: E402

TOOL = ["tcp_x", "tcp_y", "tcp_z", "tcp_qx", "tcp_qy", "tcp_qz", "tcp_qw", "gripper_width"]
BASE = ["base_x", "base_y", "base_yaw", "base_v", "base_w"]


def feature_names(width):
    """The names of an obs_state of `width` entries (docs/episode-format.md's layout)."""
    mobile = width >= len(TOOL) + len(BASE) and (width - len(TOOL)) % 2 == 1
    joints = (width - len(TOOL) - (len(BASE) if mobile else 0)) // 2
    names = [f"q{i}" for i in range(joints)] + [f"qd{i}" for i in range(joints)] + TOOL
    return names + (BASE if mobile else [])


def dataset_hash(episodes):
    """FNV-1a 64 over "episode_id:revision;" in file order, as the app computes it."""
    h = 0xCBF29CE484222325
    for e in episodes:
        for byte in f"{e['episode']['episode_id']}:{e['outcome']['revision']};".encode():
            h ^= byte
            h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def segments(episode):
    """The stretches to learn outcomes from, as (start, end, r), as the app fits them: the
    whole episode with its label, except that a VBT episode's deliberate failure (up to the
    first failure the task detected) and, in the correction protocols, the policy's drive up
    to each takeover are failures (r = -1) of their own. Empty for an unlabelled episode."""
    termination = episode["outcome"]["termination"]
    if termination == "success":
        r = 1.0
    elif termination in ("failure", "timeout"):
        r = -1.0
    else:
        return []
    n = len(episode["step"])
    protocol = episode["episode"]["protocol"]
    if protocol == "vbt":
        failed = [
            e["step"]
            for e in episode["events"]
            if e["kind"] == "failure" and not e["message"].startswith("far miss")
        ]
        at = np.flatnonzero(episode["step"] == failed[0]) if failed else []
        ends = [int(at[0]) + 1] if len(at) else []
    elif protocol == "demo":
        ends = []
    else:
        h = episode["intervention"]
        ends = [i for i in range(1, n) if h[i] and not h[i - 1]]
    parts, start = [], 0
    for end in ends:
        if start < end < n:
            parts.append((start, end, -1.0))
            start = end
    return parts + [(start, n, r)]


def returns(episode, gamma):
    """BCVA's returns under the time distance, or None for an unlabelled episode."""
    parts = segments(episode)
    if not parts:
        return None
    g = np.zeros(len(episode["step"]), dtype=np.float64)
    for start, end, r in parts:
        g[start:end] = r * gamma ** (end - 1 - np.arange(start, end, dtype=np.float64))
    return g


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", help="a folder of Tandem episodes (*.mcap)")
    parser.add_argument("--out", required=True, help="the manifest to write, NAME.monitor.json")
    parser.add_argument("--gamma", type=float, default=0.98, help="discount per step")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if not args.out.endswith(".monitor.json"):
        sys.exit(f"{args.out}: a monitor manifest is named NAME.monitor.json")

    from sklearn.neural_network import MLPRegressor
    from skl2onnx import convert_sklearn
    from skl2onnx.common.data_types import FloatTensorType

    files = sorted(
        os.path.join(args.dataset, f) for f in os.listdir(args.dataset) if f.endswith(".mcap")
    )
    if not files:
        sys.exit(f"{args.dataset}: no episodes")
    episodes = [read_episode(f) for f in files]
    robots = {(e["episode"]["robot"], e["episode"]["task"]) for e in episodes}
    if len(robots) != 1:
        sys.exit(f"{args.dataset}: episodes of several robots or tasks {sorted(robots)}")
    (robot, task), = robots
    xs, ys = [], []
    for e in episodes:
        g = returns(e, args.gamma)
        if g is not None:
            xs.append(e["obs_state"])
            ys.append(g)
    if not xs:
        sys.exit(f"{args.dataset}: no episode is labelled a success or a failure")
    x = np.concatenate(xs).astype(np.float32)
    y = np.concatenate(ys).astype(np.float32)
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    std[std < 1e-6] = 1.0
    z = (x - mean) / std

    model = MLPRegressor(hidden_layer_sizes=(64, 64), max_iter=300, random_state=args.seed)
    model.fit(z, y)
    r2 = float(model.score(z, y))

    width = x.shape[1]
    onnx_model = convert_sklearn(
        model,
        initial_types=[("features", FloatTensorType([None, width]))],
        final_types=[("value", FloatTensorType([None, 1]))],
        target_opset=13,
    )
    name = os.path.basename(args.out)[: -len(".monitor.json")]
    folder = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, f"{name}.onnx"), "wb") as f:
        f.write(onnx_model.SerializeToString())
    manifest = {
        "format_version": 1,
        "kind": "value",
        "features": {
            "source": "obs_state",
            "names": feature_names(width),
            "robot": robot,
            "task": task,
            "mean": [float(v) for v in mean],
            "std": [float(v) for v in std],
        },
        "history": 1,
        "rule": {"bcva": {"epsilon": -0.15, "nu_s": 2.0}},
        "control_hz": int(episodes[0]["episode"]["control_hz"]),
        "model": {"onnx": {"file": f"{name}.onnx"}},
        "provenance": {
            "dataset": args.dataset,
            "dataset_hash": dataset_hash(episodes),
            "episodes": len(episodes),
            "parameters": {"gamma": args.gamma, "distance": "time", "seed": args.seed,
                           "model": "sklearn MLPRegressor (64, 64)"},
            "figures": {"training_r2": r2, "training_steps": float(len(y))},
            "trainer": "examples/python/train_monitor.py",
        },
    }
    with open(args.out, "w") as f:
        json.dump(manifest, f, indent=2)
        f.write("\n")
    print(f"trained a value monitor on {len(xs)} labelled episodes ({len(y)} steps), "
          f"R^2 {r2:.3f} -> {args.out} and {name}.onnx")


if __name__ == "__main__":
    main()
