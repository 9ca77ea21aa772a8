"""Train a runtime monitor from Tandem episodes, the way a researcher's own trainer would,
and hand it back to the app as an ONNX model with its manifest.

It reads the MCAP episodes with PyPI packages only (through read_episode.py), computes BCVA's
returns with the time distance, G(s_j) = gamma^(n-1-j) * r (r = +1 for a success, -1 for a
failure or timeout; aborted and interrupted episodes have no label to learn from; a VBT
episode's deliberate failure and the policy's drive up to a takeover count as failures of
their own), reads the same features as the app's built-in monitors (obs_state, then each of
the task's objects' offset from the tool, from /tf; the MLP leaves out the velocities),
standardises them by the training set's statistics, fits a small MLP value regressor
(scikit-learn), calibrates BCVA's rule for a false-alarm budget on cross-fitted validation
stretches exactly as `tandem monitor fit` does (docs/monitor-format.md, "Calibration"),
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


def features(episode):
    """Every step's features and their names, as the app's monitors read them: obs_state,
    then each of the task's objects' position minus the tool's (`<object>_dx`, `_dy`, `_dz`)
    when /tf holds them at every step; and the objects read."""
    state = np.asarray(episode["obs_state"], dtype=np.float32)
    names = feature_names(state.shape[1])
    objects = episode["objects"]
    if not objects or any(len(v) != len(state) for v in objects.values()):
        return state, names, []
    tcp = state[:, [names.index("tcp_x"), names.index("tcp_y"), names.index("tcp_z")]]
    offsets = [objects[n] - tcp for n in objects]
    extra = [f"{n}_{axis}" for n in objects for axis in ("dx", "dy", "dz")]
    return np.concatenate([state] + offsets, axis=1), names + extra, list(objects)


def without_velocities(names):
    """The features the MLP reads: all but the joints' and base's velocities (as the app's)."""
    return [i for i, n in enumerate(names) if not (n.startswith("qd") or n in ("base_v", "base_w"))]


# Calibration, as tandem_monitor::calibrate does it.
FOLDS = 4
WARN_AHEAD_S = 1.0
RECALL_TOLERANCE = 0.1


def stretches(episode):
    """The validation traces of an episode's stretches: (start, end, success, failure index
    relative to start or None, the lead a timely warning needs in s)."""
    detected = [
        e["step"]
        for e in episode["events"]
        if e["kind"] == "failure" and not e["message"].startswith("far miss")
    ]
    at = np.flatnonzero(episode["step"] == detected[0]) if detected else []
    detected = int(at[0]) if len(at) else None
    h = episode["intervention"]
    out = []
    for start, end, r in segments(episode):
        if r > 0:
            out.append((start, end, True, None, WARN_AHEAD_S))
            continue
        inside = detected if detected is not None and start <= detected < end else None
        taken_over = inside is None and end < len(h) and bool(h[end])
        fail = (inside if inside is not None else end - 1) - start
        out.append((start, end, False, fail, 0.0 if taken_over else WARN_AHEAD_S))
    return out


def bcva_figures(epsilon, nu_s, traces, hz):
    """(failures flagged in time, false alarms over successes) of BCVA's rule on `traces`."""
    needed = max(1, int(round(nu_s * hz)))
    caught = failures = alarms = successes = 0
    for values, success, fail, ahead in traces:
        low = values < epsilon
        run, first = 0, None
        for i, v in enumerate(low):
            run = run + 1 if v else 0
            if run >= needed:
                first = i
                break
        if success:
            successes += 1
            alarms += first is not None
        else:
            failures += 1
            caught += first is not None and (fail - first) / hz >= ahead
    return (caught / failures if failures else 0.0, alarms / successes if successes else 0.0)


def calibrate(fit, data, hz, budget, seed):
    """Cross-fits `fit` (episode indices -> model) over `data` (per episode: features,
    stretches) and chooses BCVA's rule; (rule, calibration record) or (None, reason)."""
    has = [(any(not s[2] for s in st), any(s[2] for s in st)) for _, st in data]
    failing, succeeding = sum(f for f, _ in has), sum(s for _, s in has)
    if failing < 2 or succeeding < 2:
        return None, (f"{failing} episodes hold a failed stretch and {succeeding} a successful one; "
                      "calibration needs 2 of each")
    folds = min(FOLDS, failing, succeeding)
    order = np.random.default_rng(seed).permutation(len(data))
    rank = {(True, True): 0, (True, False): 1, (False, True): 2, (False, False): 3}
    order = sorted(order, key=lambda i: rank[has[i]])
    fold = np.zeros(len(data), dtype=int)
    for turn, i in enumerate(order):
        fold[i] = turn % folds
    traces = []
    for k in range(folds):
        model = fit([i for i in range(len(data)) if fold[i] != k])
        for i in np.flatnonzero(fold == k):
            x, st = data[i]
            v = model(x)
            traces += [(v[a:b], ok, f, ahead) for a, b, ok, f, ahead in st]
    # From the most reluctant rule to the readiest, as the app sweeps them.
    rules = [(-0.95 + 0.05 * i, nu) for i in range(30) for nu in (3.0, 2.0, 1.5, 1.0, 0.5, 0.25, 0.1)]
    scored = [(r, bcva_figures(r[0], r[1], traces, hz)) for r in rules]
    within = [(r, f) for r, f in scored if f[1] <= budget + 1e-9]
    if not within:
        (rule, (recall, fa)) = min(scored, key=lambda rf: (rf[1][1], -rf[1][0]))
    else:
        # A rule that waits longer may flag RECALL_TOLERANCE fewer; of those that wait
        # longest, one that flags the most, and of these the most reluctant (the first).
        best = max(f[0] for _, f in within)
        close = [(r, f) for r, f in within if f[0] >= best - RECALL_TOLERANCE - 1e-9]
        longest = max(r[1] for r, _ in close)
        waiting = [(r, f) for r, f in close if r[1] >= longest]
        most = max(f[0] for _, f in waiting)
        (rule, (recall, fa)) = [(r, f) for r, f in waiting if f[0] >= most - 1e-9][0]
    failures = sum(1 for t in traces if not t[1])
    return rule, {
        "status": "calibrated", "false_alarm_budget": budget, "folds": folds,
        "failures": failures, "successes": len(traces) - failures, "rules_tried": len(rules),
        "recall_1s_ahead": recall, "false_alarm_rate": fa, "median_lead_s": None,
    }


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
    parser.add_argument("--false-alarms", type=float, default=0.1,
                        help="calibrate the rule for at most this share of false alarms")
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
    xs, ys, stretch_lists = [], [], []
    names, objects = None, []
    for e in episodes:
        g = returns(e, args.gamma)
        if g is not None:
            x, names_e, objects_e = features(e)
            if names is not None and names_e != names:
                sys.exit(f"{args.dataset}: episodes with different features ({names_e} and {names})")
            names, objects = names_e, objects_e
            xs.append(x)
            ys.append(g)
            stretch_lists.append(stretches(e))
    if not xs:
        sys.exit(f"{args.dataset}: no episode is labelled a success or a failure")
    x = np.concatenate(xs).astype(np.float32)
    y = np.concatenate(ys).astype(np.float32)
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    std[std < 1e-6] = 1.0
    reads = without_velocities(names)
    zs = [((xe - mean) / std).astype(np.float32) for xe in xs]

    def fit(chosen):
        """An MLP regressing the returns of the episodes `chosen`."""
        model = MLPRegressor(hidden_layer_sizes=(64, 64), max_iter=300, random_state=args.seed)
        model.fit(np.concatenate([zs[i] for i in chosen])[:, reads],
                  np.concatenate([ys[i] for i in chosen]))
        return model

    def values_of(chosen):
        """V(s) of standardised features by a model fitted on the episodes `chosen`."""
        model = fit(chosen)
        return lambda z: model.predict(z[:, reads])

    hz = float(episodes[0]["episode"]["control_hz"])
    rule, calibration = calibrate(
        values_of, list(zip(zs, stretch_lists)), hz, args.false_alarms, args.seed)
    if rule is None:
        print(f"warning: the rule is not calibrated ({calibration}): the seed's thresholds are kept",
              file=sys.stderr)
        calibration = {"status": "uncalibrated", "reason": calibration}
        rule = (-0.15, 2.0)
    model = fit(range(len(zs)))
    z = np.concatenate(zs)
    r2 = float(model.score(z[:, reads], y))
    # The ONNX model takes every feature; the velocities' first-layer weights are zero.
    first = np.zeros((len(names), model.coefs_[0].shape[1]), dtype=model.coefs_[0].dtype)
    first[reads] = model.coefs_[0]
    model.coefs_[0] = first
    model.n_features_in_ = len(names)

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
            "source": "obs_state+objects" if objects else "obs_state",
            "names": names,
            **({"objects": objects} if objects else {}),
            "robot": robot,
            "task": task,
            "mean": [float(v) for v in mean],
            "std": [float(v) for v in std],
        },
        "history": 1,
        "rule": {"bcva": {"epsilon": float(rule[0]), "nu_s": float(rule[1])}},
        "calibration": calibration,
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
          f"R^2 {r2:.3f}, rule eps {rule[0]:.2f} for {rule[1]} s ({calibration['status']}) "
          f"-> {args.out} and {name}.onnx")


if __name__ == "__main__":
    main()
