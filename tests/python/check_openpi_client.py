"""CI check: openpi's reference client (PyPI `openpi-client`) talks to `tandem policy serve`:
it reads the server's metadata and gets, for random observations, the actions onnxruntime
computes from the same policy file.

    python3 tests/python/check_openpi_client.py ws://127.0.0.1:8765 models/bc.policy.json
"""

import sys
import os
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                "examples", "python"))
from policy_server import TandemPolicy  # noqa: E402
from openpi_client.websocket_client_policy import WebsocketClientPolicy  # noqa: E402


def main():
    url, manifest = sys.argv[1], sys.argv[2]
    host, port = url.removeprefix("ws://").rsplit(":", 1)
    reference = TandemPolicy(manifest)
    deadline = time.monotonic() + 30
    while True:
        try:
            client = WebsocketClientPolicy(host=host, port=int(port))
            break
        except (ConnectionRefusedError, OSError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    metadata = client.get_server_metadata()
    for key in ("action_layout", "robot", "task", "state_width"):
        if key not in metadata:
            sys.exit(f"the metadata {metadata} has no `{key}`")
    rng = np.random.default_rng(0)
    width = metadata["state_width"]
    symmetry = metadata.get("yaw_symmetry", [])
    objects = sum(3 + (2 if k < len(symmetry) and symmetry[k] > 0 else 0)
                  for k in range(len(metadata["objects"])))
    for _ in range(20):
        obs = {
            "observation/state": rng.normal(size=width).astype(np.float32),
            "observation/objects": rng.normal(size=objects).astype(np.float32),
            "prompt": "lift the cube",
        }
        got = np.asarray(client.infer(obs)["actions"], dtype=np.float32)
        want = reference.infer(obs)
        if got.shape != want.shape or not np.allclose(got, want, atol=1e-4):
            sys.exit(f"the app's server answered {got}, onnxruntime computes {want}")
    print(f"openpi-client got the right actions from {url} (metadata {metadata})")


if __name__ == "__main__":
    main()
