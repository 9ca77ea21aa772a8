"""Serve a policy to Tandem over openpi's WebSocket policy protocol (docs/policy-format.md).

The server sends its metadata (what the policy reads and how its actions are laid out) as
the first frame, then answers each observation (a msgpack map: `observation/state`,
`observation/objects`, `observation/<camera>`, `prompt`) with `{"actions": [H, 9],
"server_timing": {"infer_ms": ...}}`; an exception is sent as a text frame with its
traceback and the connection closed with 1011, as openpi's own server does. numpy arrays are
packed by openpi-client's encoder when it is installed (PyPI `openpi-client`), else by the
same few lines here.

Out of the box it serves a Tandem policy file (NAME.policy.json beside NAME.onnx, as
train_policy.py writes it) with onnxruntime:

    pip install websockets msgpack numpy onnxruntime
    python3 examples/python/policy_server.py models/bc.policy.json --port 8000
    tandem record --protocol hg-dagger --policy ws://127.0.0.1:8000 --episodes 5

Your own PyTorch policy is one adapter away: give the server any object with
`infer(obs) -> actions [H, 9]` and `metadata`. For a LeRobot policy:

    from lerobot.policies.act.modeling_act import ACTPolicy
    policy = ACTPolicy.from_pretrained("you/act_lift").eval()
    class LeRobotAdapter:
        metadata = {"action_layout": "twist", "frame": "world"}
        def infer(self, obs):
            batch = {"observation.state": torch.from_numpy(obs["observation/state"])[None]}
            return policy.select_action(batch)[0].numpy()[None]
    serve(LeRobotAdapter(), "0.0.0.0", 8000)

(the policy must have been trained on Tandem's action layout: `tandem export lerobot` writes
the dataset it trains on.) `--delay-ms N` answers N ms late, to try a slow policy.
"""

import argparse
import json
import os
import sys
import time
import traceback

import numpy as np

try:  # the reference encoder of openpi's protocol
    from openpi_client import msgpack_numpy
except ImportError:  # the same, for a machine without openpi-client
    import functools

    import msgpack

    class msgpack_numpy:  # noqa: N801 (the module's name)
        @staticmethod
        def pack_array(obj):
            if isinstance(obj, np.ndarray):
                return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str,
                        b"shape": obj.shape}
            if isinstance(obj, np.generic):
                return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
            return obj

        @staticmethod
        def unpack_array(obj):
            if b"__ndarray__" in obj:
                return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]),
                                  shape=obj[b"shape"])
            if b"__npgeneric__" in obj:
                return np.dtype(obj[b"dtype"]).type(obj[b"data"])
            return obj

        Packer = functools.partial(msgpack.Packer, default=pack_array.__func__)
        unpackb = functools.partial(msgpack.unpackb, object_hook=unpack_array.__func__)


class TandemPolicy:
    """A Tandem policy file (ONNX model and manifest) run with onnxruntime."""

    def __init__(self, manifest_path):
        import onnxruntime

        with open(manifest_path) as f:
            self.manifest = json.load(f)
        features = self.manifest["features"]
        actions = self.manifest["actions"]
        model = self.manifest["model"].get("onnx")
        if model is None:
            sys.exit(f"{manifest_path}: only ONNX policies are served (the built-in MLP runs "
                     "in the app itself)")
        path = os.path.join(os.path.dirname(os.path.abspath(manifest_path)), model["file"])
        self.session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
        self.x_mean = np.array(features["mean"], dtype=np.float32)
        self.x_std = np.array(features["std"], dtype=np.float32)
        self.y_mean = np.array(actions.get("mean") or [0.0] * 9, dtype=np.float32)
        self.y_std = np.array(actions.get("std") or [1.0] * 9, dtype=np.float32)
        self.horizon = actions["horizon"]
        # Each object adds its offset from the tool (3), and the sine and cosine of its heading
        # from the tool's where the policy reads it (a `yaw_symmetry` above 0).
        symmetry = features.get("yaw_symmetry", [])
        objects = features.get("objects", [])
        objects_width = sum(3 + (2 if k < len(symmetry) and symmetry[k] > 0 else 0)
                            for k in range(len(objects)))
        obs_width = len(features["names"]) - objects_width
        self.metadata = {
            "action_layout": actions["layout"],
            "frame": actions.get("frame", "base"),
            "replan_steps": actions.get("schedule", {}).get("replan_steps", 1),
            "objects": features.get("objects", []),
            "history": self.manifest["history"],
            "robot": features["robot"],
            "task": features["task"],
            "state_width": obs_width,
        }
        if symmetry:
            self.metadata["yaw_symmetry"] = symmetry

    def infer(self, obs):
        x = np.concatenate([obs["observation/state"], obs["observation/objects"]], axis=-1)
        z = ((x - self.x_mean) / self.x_std).astype(np.float32).reshape(1, -1)
        (out,) = self.session.run(["actions"], {"features": z})
        return (out.reshape(self.horizon, -1) * self.y_std + self.y_mean).astype(np.float32)


def serve(policy, host, port, delay_ms=0.0, log=None):
    """Serves `policy` (an object with `metadata` and `infer(obs)`) until interrupted."""
    from websockets.sync.server import serve as websocket_serve

    packer = msgpack_numpy.Packer()
    log_file = open(log, "a") if log else None

    def handle(websocket):
        websocket.send(packer.pack(policy.metadata))
        for message in websocket:
            if isinstance(message, str):
                continue
            try:
                started = time.monotonic()
                obs = msgpack_numpy.unpackb(message)
                if delay_ms > 0:
                    time.sleep(delay_ms / 1000.0)
                actions = np.asarray(policy.infer(obs), dtype=np.float32)
                infer_ms = (time.monotonic() - started) * 1000.0
                websocket.send(packer.pack({"actions": actions,
                                            "server_timing": {"infer_ms": infer_ms}}))
                if log_file:
                    log_file.write(json.dumps({
                        "state": [float(v) for v in obs["observation/state"].ravel()],
                        "actions": actions.tolist(),
                    }) + "\n")
                    log_file.flush()
            except Exception:
                websocket.send(traceback.format_exc())
                websocket.close(1011, "Internal server error. Traceback included in previous frame.")
                raise

    with websocket_serve(handle, host, port, compression=None, max_size=None) as server:
        print(f"serving on ws://{host}:{port}", flush=True)
        server.serve_forever()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="a Tandem policy file, NAME.policy.json (ONNX)")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--delay-ms", type=float, default=0.0,
                        help="answer this many ms late (to try a slow policy)")
    parser.add_argument("--log", help="append every observation's state and the actions "
                                      "answered to this JSON-lines file")
    args = parser.parse_args()
    serve(TandemPolicy(args.policy), args.host, args.port, args.delay_ms, args.log)


if __name__ == "__main__":
    main()
