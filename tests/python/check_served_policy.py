"""CI check: an episode driven by a served policy records, as each step's `policy_action`,
what the server answered to the state it was shown (the previous step's `obs_state`), and
marks the steps it had no answer for as late.

    python3 tests/python/check_served_policy.py EPISODE.mcap --log served.jsonl
"""

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                "examples", "python"))
from read_episode import read_episode  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("episode")
    parser.add_argument("--log", required=True, help="the server's --log file")
    args = parser.parse_args()
    served = {}
    with open(args.log) as f:
        for line in f:
            entry = json.loads(line)
            key = tuple(np.float32(v) for v in entry["state"])
            served[key] = np.array(entry["actions"], dtype=np.float32).reshape(-1)
    data = read_episode(args.episode)
    obs, proposed, late = data["obs_state"], data["policy_action"], data["policy_late"]
    checked = 0
    for t in range(1, len(obs)):
        if late[t]:
            continue
        answer = served.get(tuple(obs[t - 1]))
        if answer is None:
            sys.exit(f"step {t}: the server was never shown the state before it")
        # The gripper's target is clamped to the robot's opening; the rest is as answered.
        keep = [i for i in range(9) if i != 6]
        if not np.allclose(proposed[t][keep], answer[keep], atol=1e-5):
            sys.exit(f"step {t}: recorded {proposed[t]}, the server answered {answer}")
        checked += 1
    if checked < 0.9 * (len(obs) - 1):
        sys.exit(f"only {checked} of {len(obs) - 1} steps were answered in time on localhost")
    latency = data["policy_latency_ms"]
    if np.isnan(latency).any():
        sys.exit("a step has no policy_latency_ms")
    print(f"{args.episode}: {checked} steps' policy actions are the server's answers "
          f"(round trip median {np.median(latency):.2f} ms)")


if __name__ == "__main__":
    main()
