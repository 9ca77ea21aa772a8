"""Read a Tandem episode file the way a trainer would: metadata, labels, steps, rewards,
phases, interventions, the policy's and the human's actions, the derived step classes
(normal / intervention / failure), events, the monitor's samples and one camera as numpy arrays, with CRC
validation on.

Needs only the PyPI packages `mcap`, `mcap-protobuf-support` and `numpy`, and `av` (FFmpeg)
to decode a camera recorded as H.264 (the default; `--video raw` episodes need no decoder):

    pip install mcap mcap-protobuf-support numpy av
    python3 examples/python/read_episode.py datasets/demo/lift-00000-....mcap

With `--report report.json` (written by `tandem record --report`), it also checks that what
it read matches what the recorder says it wrote, and exits non-zero if not.
"""

import argparse
import json
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


# The objects each task's scene holds, as /tf names them (tandem_sim's TaskKind::object_names).
TASK_OBJECTS = {"lift": ["cube"], "door": ["door", "lever"]}
# How many times each of them looks the same in a turn about the vertical, where a fitted
# policy reads which way it faces from the tool; 0: not read (TaskKind::object_yaw_symmetry).
TASK_YAW_SYMMETRY = {"lift": [4], "door": [0, 0]}


def heading(qx, qy, qz, qw):
    """The heading about the world's vertical of a quaternion's x axis (rad)."""
    return np.arctan2(2.0 * (qx * qy + qz * qw), 1.0 - 2.0 * (qy * qy + qz * qz))


def read_episode(path, camera=None):
    """Returns a dict of numpy arrays and metadata for one episode."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        metadata = {}
        revisions = []
        for record in reader.iter_metadata():
            if record.name == "label_revision":
                revisions.append(dict(record.metadata))
            else:
                metadata[record.name] = dict(record.metadata)
        episode = metadata["episode"]
        outcome = metadata["outcome"]
        cameras = json.loads(episode["cameras"])
        camera = camera or (cameras[0] if cameras else None)

        steps, step_times = [], []
        for _, _, message in reader.iter_messages(topics=["/episode/step"]):
            steps.append(json.loads(message.data))
            step_times.append(message.log_time)
        labels = {}
        for _, _, message in reader.iter_messages(topics=["/episode/labels"]):
            label = json.loads(message.data)
            labels[label["step"]] = label["class"]
        events = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/episode/events"])]
        monitor = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/monitor"])]
        images, image_steps, image_times = [], [], []
        if camera is not None:
            topics = {c.topic for c in reader.get_summary().channels.values()}
            video = f"/camera/{camera}/video"
            if video in topics:
                # H.264 (foxglove.CompressedVideo, Annex B, one frame per message), decoded
                # by FFmpeg through PyPI `av` (needed only for such episodes).
                import av

                codec = av.CodecContext.create("h264", "r")
                pending = []  # (step, log time) of the frames sent, in order
                for _, _, message, frame in reader.iter_decoded_messages(topics=[video]):
                    assert frame.format == "h264", frame.format
                    pending.append((message.sequence, message.log_time))
                    for picture in codec.decode(av.Packet(frame.data)):
                        step, time = pending.pop(0)
                        images.append(picture.to_ndarray(format="rgb24"))
                        image_steps.append(step)
                        image_times.append(time)
                for picture in codec.decode(None):
                    step, time = pending.pop(0)
                    images.append(picture.to_ndarray(format="rgb24"))
                    image_steps.append(step)
                    image_times.append(time)
            for _, _, message, image in reader.iter_decoded_messages(topics=[f"/camera/{camera}/image"]):
                assert image.encoding == "rgb8", image.encoding
                pixels = np.frombuffer(image.data, dtype=np.uint8)
                pixels = pixels.reshape(image.height, image.step)[:, : image.width * 3]
                images.append(pixels.reshape(image.height, image.width, 3))
                image_steps.append(message.sequence)
                image_times.append(message.log_time)
        urdf = [a.data.decode() for a in reader.iter_attachments() if a.media_type == "application/xml"]
        # Where the task's objects are at every step (world, m), from /tf: what the monitors'
        # and policies' `obs_state+objects` features read.
        names = TASK_OBJECTS.get(episode["task"], [])
        objects = {name: [] for name in names}
        headings = {name: [] for name in names}
        for _, _, _, frame in reader.iter_decoded_messages(topics=["/tf"]):
            for tf in frame.transforms:
                if tf.child_frame_id in objects:
                    p, q = tf.translation, tf.rotation
                    objects[tf.child_frame_id].append((p.x, p.y, p.z))
                    headings[tf.child_frame_id].append(heading(q.x, q.y, q.z, q.w))

    def actions(key):
        """A step field that is absent on some steps, as rows of NaN there."""
        width = len(steps[0]["action"]) if steps else 9
        return np.array(
            [s.get(key) or [np.nan] * width for s in steps], dtype=np.float32
        ).reshape(len(steps), width)

    return {
        "episode": episode,
        "outcome": outcome,
        "labels_rule": metadata.get("labels"),
        "revisions": revisions,
        "step": np.array([s["step"] for s in steps], dtype=np.int64),
        "t": np.array([s["t"] for s in steps], dtype=np.float64),
        "step_log_time_ns": np.array(step_times, dtype=np.int64),
        "obs_state": np.array([s["obs_state"] for s in steps], dtype=np.float32),
        "action": np.array([s["action"] for s in steps], dtype=np.float32),
        "reward": np.array([s["reward"] for s in steps], dtype=np.float32),
        "intervention": np.array([s["intervention"] for s in steps], dtype=bool),
        "done": np.array([s["done"] for s in steps], dtype=bool),
        "phase": [s["phase"] for s in steps],
        "action_source": [s["action_source"] for s in steps],
        "command_frame": [s.get("command_frame", "") for s in steps],
        "policy_action": actions("policy_action"),
        "human_action": actions("human_action"),
        "label": [labels.get(s["step"]) for s in steps],
        "events": events,
        "monitor": monitor,
        "camera": camera,
        "images": np.stack(images) if images else np.zeros((0, 0, 0, 3), dtype=np.uint8),
        "image_steps": np.array(image_steps, dtype=np.int64),
        "image_log_time_ns": np.array(image_times, dtype=np.int64),
        "urdf": urdf[0] if urdf else None,
        "objects": {n: np.array(v, dtype=np.float32).reshape(-1, 3) for n, v in objects.items()},
        "object_headings": {n: np.array(v, dtype=np.float32) for n, v in headings.items()},
        "policy_latency_ms": np.array(
            [s.get("policy_latency_ms", np.nan) for s in steps], dtype=np.float32
        ),
        "policy_late": np.array([s.get("policy_late", False) for s in steps], dtype=bool),
    }


def check_linear(data):
    """Every file is one trajectory from its reset: steps 0..n-1 in order, time increasing;
    a rewound take's branch says where its own steps begin (a `rewind` event there)."""
    problems = []
    n = len(data["step"])
    if not np.array_equal(data["step"], np.arange(n)):
        problems.append("steps are not numbered 0..n-1 in order")
    if n > 1 and not np.all(np.diff(data["t"]) > 0):
        problems.append("step times do not increase")
    if len(data["image_steps"]) and (data["image_steps"].max() >= n or data["image_steps"].min() < 0):
        problems.append("an image belongs to a step the file does not have")
    episode = data["episode"]
    if "branch_of" in episode:
        at = int(episode["branch_step"])
        if not 0 < at <= n:
            problems.append(f"branch_step {at} outside the file's {n} steps")
        if not any(e["kind"] == "rewind" and e["step"] == at for e in data["events"]):
            problems.append(f"no rewind event at branch_step {at}")
    return problems


def check_against_report(path, data, report):
    """Compares what was read with the recorder's report; returns a list of mismatches."""
    entry = next((e for e in report if e["path"].endswith(path.split("/")[-1])), None)
    if entry is None:
        return [f"{path} is not in the report"]
    problems = []
    outcome = data["outcome"]
    n = len(data["step"])
    interventions = int(np.sum(data["intervention"][1:] & ~data["intervention"][:-1])) + int(
        n > 0 and data["intervention"][0]
    )

    def expect(what, got, want):
        if got != want:
            problems.append(f"{what}: read {got!r}, the recorder reported {want!r}")

    expect("steps", n, entry["num_steps"])
    expect("outcome num_steps", int(outcome["num_steps"]), entry["num_steps"])
    expect("termination", outcome["termination"], entry["termination"])
    expect("success", outcome["success"] == "true", entry["success"])
    expect("failure_reason", outcome["failure_reason"], entry["failure_reason"])
    expect("interventions", interventions, entry["num_interventions"])
    if not np.isclose(float(np.sum(data["reward"], dtype=np.float64)), entry["total_reward"]):
        problems.append(f"total reward {np.sum(data['reward'])} != {entry['total_reward']}")
    expect("steps in order", data["step"].tolist(), list(range(n)))
    expect("last step done", bool(data["done"][-1]) if n else None, True)
    if n and not np.array_equal(data["obs_state"][-1], np.array(entry["final_obs_state"], dtype=np.float32)):
        problems.append("the last obs_state differs from the recorder's")
    if entry["cameras"]:
        expect("images", len(data["images"]), entry["images_per_camera"])
        if len(data["images"]):
            expect("image shape", data["images"].shape[1:], (360, 640, 3))
            if int(data["images"].std()) == 0:
                problems.append("the images are blank")
            # Each image is logged at the time of the step it shows.
            shown = data["image_steps"]
            if shown.min() < 0 or shown.max() >= n:
                problems.append("images of steps the episode does not have")
            else:
                late = data["image_log_time_ns"] != data["step_log_time_ns"][shown]
                if late.any():
                    problems.append(f"{int(late.sum())} images not stamped at their step's time")
    if data["urdf"] is None or "<robot" not in data["urdf"]:
        problems.append("no URDF attachment")
    problems += check_protocol(data, entry)
    return problems


def phases_in_order(phases):
    """The distinct phases of the steps, in the order they first appear."""
    order = []
    for phase in phases:
        if not order or order[-1] != phase:
            order.append(phase)
    return order


def check_protocol(data, entry):
    """The protocol's promises, read back: checks, phases, who drove, derived labels."""
    problems = []
    protocol = data["episode"]["protocol"]
    checks = {k: v for k, v in data["outcome"].items() if k in entry.get("checks", {})}
    if checks != entry.get("checks", {}):
        problems.append(f"protocol checks {checks} != {entry.get('checks')}")
    if None in data["label"]:
        problems.append("steps without a derived label")
    interventions = data["intervention"]
    human = np.array([s == "human" for s in data["action_source"]], dtype=bool)
    if protocol == "vbt" and data["outcome"].get("vbt_valid") == "true":
        if phases_in_order(data["phase"]) != ["fail", "recover", "succeed"]:
            problems.append(f"VBT phases {phases_in_order(data['phase'])}")
        n = len(data["reward"])
        if not np.isclose(float(data["reward"].sum()), 1 - 0.01 * (n - 1), atol=1e-3):
            problems.append(f"VBT reward sum {data['reward'].sum()} over {n} steps")
    if protocol == "robot_gated" and len(data["monitor"]) != len(data["step"]):
        problems.append(f"{len(data['monitor'])} monitor samples for {len(data['step'])} steps")
    if protocol in ("hg_dagger", "robot_gated"):
        if not np.array_equal(interventions, human):
            problems.append("intervention differs from the human driving")
        if np.isnan(data["policy_action"]).any():
            problems.append("steps without the policy's action")
        takeovers = sum(1 for e in data["events"] if e["kind"] == "takeover")
        if takeovers != int(data["outcome"]["num_interventions"]):
            problems.append(f"{takeovers} takeover events for {data['outcome']['num_interventions']} interventions")
    if protocol == "dagger_label":
        if interventions.any():
            problems.append("labelling never intervenes")
        if np.isnan(data["human_action"]).any():
            problems.append("steps without the human's label")
    return problems


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+")
    parser.add_argument("--camera", help="camera to read (default: the first recorded)")
    parser.add_argument("--report", help="tandem record --report file to check against")
    args = parser.parse_args()
    report = json.load(open(args.report)) if args.report else None
    failed = False
    for path in args.files:
        data = read_episode(path, args.camera)
        classes = {c: data["label"].count(c) for c in ("normal", "intervention", "failure")}
        print(
            f"{path}: task {data['episode']['task']}, protocol {data['episode']['protocol']}, "
            f"{len(data['step'])} steps, {data['outcome']['termination']}, "
            f"reward {data['reward'].sum():g}, phases {phases_in_order(data['phase'])[:6]}, "
            f"{data['outcome']['num_interventions']} interventions, labels {classes}, "
            f"obs_state {data['obs_state'].shape}, action {data['action'].shape}, "
            f"camera {data['camera']} images {data['images'].shape}"
        )
        if "branch_of" in data["episode"]:
            print(
                f"  branch of {data['episode']['branch_of']} at step {data['episode']['branch_step']}"
            )
        problems = check_linear(data)
        for p in problems:
            print(f"  NOT LINEAR {p}")
        failed |= bool(problems)
        if report is not None:
            problems = check_against_report(path, data, report)
            for p in problems:
                print(f"  MISMATCH {p}")
            failed |= bool(problems)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
