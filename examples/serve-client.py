#!/usr/bin/env python3
"""A robot's side of `loci serve --stdio`, with the standard library only.

Streams one path of a path file (`loci paths`) through a live session: for every pose its
annotations (from an annotation JSONL: `loci simulate`, `loci extract`), then the odometry to
the next pose, as a robot's camera and wheels would; prints each estimate as the fields of a
ROS `geometry_msgs/PoseWithCovarianceStamped` (docs/serve.md, "On a robot"), one JSON line
each, and a last line with the final error against the path's true end (which the session
never sees).

    python3 examples/serve-client.py MAP.lmap PATHS.json ANNOTATIONS.jsonl [PATH_INDEX]

The `loci` binary is `$LOCI_BIN`, else `loci` on the PATH.
"""

import json
import math
import os
import subprocess
import sys

UNKNOWN = 1e6  # variance of what LOCI does not estimate (z, roll, pitch, yaw)


def pose_with_covariance(estimate):
    """The estimate as PoseWithCovarianceStamped fields (frame `map`, REP 103/105)."""
    c = estimate["cov_m2"] or [[UNKNOWN, 0.0], [0.0, UNKNOWN]]
    cov = [0.0] * 36
    cov[0], cov[1], cov[6], cov[7] = c[0][0], c[0][1], c[1][0], c[1][1]
    for i in (14, 21, 28, 35):
        cov[i] = UNKNOWN
    return {
        "header": {"frame_id": "map", "id": estimate["id"]},
        "pose": {
            "pose": {
                "position": {"x": estimate["mean_x_m"], "y": estimate["mean_y_m"], "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            },
            "covariance": cov,
        },
        "converged": estimate["converged"],
        "lost": estimate["lost"],
    }


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    map_file, paths_file, annotations_file = sys.argv[1:4]
    index = int(sys.argv[4]) if len(sys.argv) > 4 else 0
    with open(paths_file) as f:
        path = json.load(f)["paths"][index]
    records = {}
    with open(annotations_file) as f:
        for line in f:
            r = json.loads(line)
            records[r["panorama_id"]] = r
    loci = os.environ.get("LOCI_BIN", "loci")
    session = subprocess.Popen(
        [loci, "serve", "--map", map_file, "--stdio", "--observations", "msm"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    n = len(path["positions_m"])
    last = None
    for k in range(n):
        pid = path.get("panorama_ids", [None] * n)[k] if "panorama_ids" in path else None
        pid = pid or f"path{path['id']}-step{k}"
        message = {"type": "annotations", "id": pid, "annotations": records[pid]["annotations"]}
        session.stdin.write(json.dumps(message) + "\n")
        session.stdin.flush()
        last = json.loads(session.stdout.readline())
        if last["type"] == "error":
            sys.exit(f"serve: {last['message']}")
        print(json.dumps(pose_with_covariance(last)))
        if k + 1 < n:
            dx, dy = path["odometry_m"][k]
            session.stdin.write(json.dumps({"type": "odometry", "dx_m": dx, "dy_m": dy}) + "\n")
    session.stdin.close()
    session.wait()
    tx, ty = path["positions_m"][-1]
    error = math.hypot(last["mean_x_m"] - tx, last["mean_y_m"] - ty)
    print(json.dumps({"poses": n, "final_error_m": error, "converged": last["converged"]}))


if __name__ == "__main__":
    main()
