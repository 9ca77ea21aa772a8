"""CI check: a `tandem export lerobot` dataset reads back with the consumers' own libraries as
LeRobot v3.0 reads it, and holds what the episodes hold.

    python3 tests/python/check_lerobot.py DATASET_DIR EPISODE.mcap ...

- `meta/info.json` has every key LeRobot's `DatasetInfo` has; its totals are the tables';
- the data files load with HF `datasets` under the features LeRobot derives from `info.json`
  (`get_hf_features_from_features`: scalars as values, vectors as fixed-length sequences,
  videos skipped), which refuses an undeclared column;
- `meta/tasks.parquet` gives each task string as pandas' index (`tasks.iloc[i].name`);
- the episodes table's `dataset_from_index` / `dataset_to_index` (exclusive) and video
  timestamps locate every episode's rows and frames;
- each episode's rows equal its steps (state, action, reward, done, intervention, labels);
- every video (PyPI `av`) has one frame per row, at `k / fps`, and the frame LeRobot would
  decode for a step is close to the recorded image (PSNR).
"""

import argparse
import json
import os
import sys

import av
import datasets
import numpy as np
import pandas as pd
import pyarrow.parquet as pq

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                "examples", "python"))
from read_episode import read_episode  # noqa: E402

INFO_KEYS = ["codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
             "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits",
             "data_path", "video_path", "features"]
DEFAULT_FEATURES = ["timestamp", "frame_index", "episode_index", "index", "task_index"]
STATS = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"]
SIRIUS_DEMO, SIRIUS_ROBOT, SIRIUS_HUMAN, SIRIUS_PRE = -1, 0, 1, -10


def hf_features(features):
    """LeRobot's get_hf_features_from_features (datasets/feature_utils.py)."""
    out = {}
    for key, ft in features.items():
        if ft["dtype"] == "video":
            continue
        if ft["dtype"] == "image":
            out[key] = datasets.Image()
        elif tuple(ft["shape"]) == (1,):
            out[key] = datasets.Value(dtype=ft["dtype"])
        else:
            assert len(ft["shape"]) == 1, (key, ft)
            out[key] = datasets.Sequence(length=ft["shape"][0], feature=datasets.Value(ft["dtype"]))
    return datasets.Features(out)


def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 10 * np.log10(255.0 ** 2 / max(mse, 1e-12))


def sirius_modes(episode):
    demo = episode["episode"]["protocol"] in ("demo", "vbt")
    modes = np.array([SIRIUS_DEMO if demo else (SIRIUS_HUMAN if s == "human" else SIRIUS_ROBOT)
                      for s in episode["action_source"]], dtype=np.int64)
    labels = np.where(np.array([c == "failure" for c in episode["label"]]), SIRIUS_PRE, modes)
    return modes, labels


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("episodes", nargs="+", help="the exported episode files, in order")
    parser.add_argument("--min-psnr", type=float, default=30.0)
    args = parser.parse_args()
    root = args.dataset

    info = json.load(open(os.path.join(root, "meta", "info.json")))
    missing = [k for k in INFO_KEYS if k not in info]
    assert not missing, f"info.json lacks {missing}"
    assert info["codebase_version"] == "v3.0", info["codebase_version"]
    features = info["features"]
    for key in DEFAULT_FEATURES:
        assert key in features, f"info.json declares no `{key}`"
    fps = info["fps"]

    # The data, as LeRobot's loader reads it.
    data_files = sorted(
        os.path.join(d, f) for d, _, fs in os.walk(os.path.join(root, "data")) for f in fs
    )
    data = datasets.Dataset.from_parquet(data_files, features=hf_features(features))
    assert len(data) == info["total_frames"], (len(data), info["total_frames"])
    table = data.with_format("numpy")
    index = table["index"]
    assert (index == np.arange(len(data))).all(), "index is not the row position"

    tasks = pd.read_parquet(os.path.join(root, "meta", "tasks.parquet"))
    assert len(tasks) == info["total_tasks"]
    for i in range(len(tasks)):
        assert tasks.iloc[i]["task_index"] == i
        assert isinstance(tasks.iloc[i].name, str), f"task {i} has no string index"

    episode_files = sorted(
        os.path.join(d, f) for d, _, fs in os.walk(os.path.join(root, "meta", "episodes"))
        for f in fs
    )
    meta = pd.concat([pq.read_table(f).to_pandas() for f in episode_files], ignore_index=True)
    assert len(meta) == info["total_episodes"] == len(args.episodes), (len(meta), info)
    assert (meta["episode_index"] == np.arange(len(meta))).all()
    video_keys = [k for k, f in features.items() if f["dtype"] == "video"]
    stats = json.load(open(os.path.join(root, "meta", "stats.json")))
    for key, ft in features.items():
        if ft["dtype"] == "string":
            continue
        assert key in stats, f"stats.json has no `{key}`"
        for s in STATS:
            assert s in stats[key], f"stats.json: `{key}` has no `{s}`"
            assert f"stats/{key}/{s}" in meta.columns, f"episodes table: no stats/{key}/{s}"
    for key in video_keys:
        assert np.array(stats[key]["mean"]).shape == (3, 1, 1), stats[key]["mean"]

    worst = {}
    for e, path in enumerate(args.episodes):
        row = meta.iloc[e]
        lo, hi = int(row["dataset_from_index"]), int(row["dataset_to_index"])
        episode = read_episode(path)
        n = len(episode["step"])
        assert hi - lo == n == row["length"], f"{path}: rows {lo}..{hi} for {n} steps"
        assert row["tandem_episode_id"] == episode["episode"]["episode_id"]
        rows = table[lo:hi]
        assert (rows["episode_index"] == e).all() and (rows["frame_index"] == np.arange(n)).all()
        assert np.allclose(rows["timestamp"], np.arange(n) / fps, atol=1e-6)
        np.testing.assert_array_equal(rows["observation.state"], episode["obs_state"])
        np.testing.assert_array_equal(rows["action"], episode["action"])
        np.testing.assert_array_equal(rows["next.reward"], episode["reward"])
        np.testing.assert_array_equal(rows["next.done"], episode["done"])
        np.testing.assert_array_equal(rows["intervention"], episode["intervention"])
        assert list(rows["phase"]) == episode["phase"]
        assert list(rows["step_class"]) == [c or "" for c in episode["label"]]
        modes, labels = sirius_modes(episode)
        np.testing.assert_array_equal(rows["action_mode"], modes)
        np.testing.assert_array_equal(rows["intv_label"], labels)
        if "policy_action" in features:
            np.testing.assert_array_equal(rows["policy_action"], episode["policy_action"])
        task = tasks.iloc[int(rows["task_index"][0])].name
        assert task == (episode["episode"]["instruction"] or episode["episode"]["task"]), task

        for key in video_keys:
            camera = key.removeprefix("observation.images.")
            recorded = read_episode(path, camera=camera)
            chunk, file = int(row[f"videos/{key}/chunk_index"]), int(row[f"videos/{key}/file_index"])
            video = os.path.join(root, info["video_path"].format(
                video_key=key, chunk_index=chunk, file_index=file))
            start = float(row[f"videos/{key}/from_timestamp"])
            end = float(row[f"videos/{key}/to_timestamp"])
            assert abs((end - start) - n / fps) < 1e-6, (start, end, n)
            with av.open(video) as container:
                stream = container.streams.video[0]
                assert stream.codec_context.name == "h264", stream.codec_context.name
                frames = {}
                for frame in container.decode(stream):
                    t = float(frame.pts * stream.time_base)
                    if start - 1e-4 <= t < end - 1e-4:
                        frames[round((t - start) * fps)] = (t, frame.to_ndarray(format="rgb24"))
            assert sorted(frames) == list(range(n)), f"{video}: frames {sorted(frames)[:5]}… for {n} rows"
            for k, (t, _) in frames.items():
                assert abs(t - (start + k / fps)) <= 1e-4, f"{video}: frame {k} at {t}"
            shown = recorded["image_steps"]
            for i, step in enumerate(shown):
                if step < n:
                    p = psnr(frames[int(step)][1], recorded["images"][i])
                    worst[key] = min(worst.get(key, np.inf), p)
    for key, p in worst.items():
        print(f"{key}: worst PSNR against the recorded frames {p:.1f} dB")
        assert p >= args.min_psnr, f"{key}: a frame is {p:.1f} dB from the recorded one"
    print(f"{root}: LeRobot v3.0, {info['total_episodes']} episodes, {len(data)} frames, "
          f"{len(video_keys)} video stream(s): ok")


if __name__ == "__main__":
    main()
