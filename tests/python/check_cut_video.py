"""CI check: an H.264 episode cut off mid-write and recovered by `tandem episode recover` still
decodes: every camera frame the recovered file holds comes out of the Python reader (PyPI
`av`), from the stream's first keyframe to its last whole frame.

    python3 tests/python/check_cut_video.py RECOVERED.mcap ...
"""

import json
import os
import sys

from mcap.reader import make_reader

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                "examples", "python"))
from read_episode import read_episode  # noqa: E402


def main():
    for path in sys.argv[1:]:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        counts = summary.statistics.channel_message_counts
        episode = read_episode(path)
        assert episode["outcome"]["termination"] == "interrupted", episode["outcome"]
        for camera in json.loads(episode["episode"]["cameras"]):
            topic = f"/camera/{camera}/video"
            stored = sum(n for c, n in counts.items() if summary.channels[c].topic == topic)
            decoded = read_episode(path, camera=camera)
            assert stored > 0, f"{path}: no {topic}"
            assert len(decoded["images"]) == stored, f"{path}: {len(decoded['images'])} of {stored} frames decode"
            print(f"{path}: {camera}: all {stored} frames of the cut stream decode "
                  f"({len(episode['step'])} steps kept)")


if __name__ == "__main__":
    main()
