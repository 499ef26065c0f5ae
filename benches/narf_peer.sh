#!/usr/bin/env bash
# NARF speed against PCL 1.13 NarfKeypoint on the same input in the same sitting (issue 4
# item 7): the b_narf oracle's 640×480 Kinect depth image (../shared/oracles/b_narf/depth.npy,
# intrinsics fx = fy = 525, cx = 320, cy = 240), support 0.2 m and 0.04 m. PCL: pcl_extra narf
# -organized 1 (single-threaded; its core_ms is TicToc around NarfKeypoint::compute, the
# range image already built). Ours: the criterion bench `keypoints` (narf_keypoints on a built
# range image: borders + interest + selection, all cores or RAYON_NUM_THREADS). For each support
# ours and PCL run back to back; prints both, the ratio PCL / ours and the load average.
#   bash benches/narf_peer.sh          (REPEAT=3 PCL runs each, median)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
# PCL_EXTRA overrides the binary (../shared is read-only on some machines: build a copy elsewhere).
PCL="${PCL_EXTRA:-$ROOT/../shared/peers/pcl_extra/pcl_extra}"
DEPTH="$ROOT/../shared/oracles/b_narf/depth.npy"
REPEAT=${REPEAT:-3}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
[[ -x "$PCL" ]] || { echo "missing $PCL (bash ../shared/peers/pcl_extra/build.sh)" >&2; exit 1; }
CRIT="${CARGO_TARGET_DIR:-$ROOT/target}/criterion"
echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
cargo bench --bench keypoints --no-run >/dev/null 2>&1
# Organized binary PCD from the depth image (NaN = no return), as make_oracles.py builds it.
python3 - "$DEPTH" "$OUT/organized.pcd" <<'PY'
import sys, numpy as np
d = np.load(sys.argv[1]).astype(np.float32)
h, w = d.shape
u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
z = np.where(np.isfinite(d) & (d > 0), d, np.nan).astype(np.float32)
x = (u - np.float32(320)) * z * np.float32(1 / 525.0)
y = (v - np.float32(240)) * z * np.float32(1 / 525.0)
pts = np.stack([x, y, z], -1).reshape(-1, 3).astype('<f4')
hdr = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
       f"WIDTH {w}\nHEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {w*h}\nDATA binary\n")
open(sys.argv[2], "wb").write(hdr.encode() + pts.tobytes())
PY
for s in 0.2 0.04; do
  cargo bench --bench keypoints -- --noplot --warm-up-time 1 --measurement-time 3 --sample-size 10 \
    "narf_b_narf/support_$s\$" 2>&1 | grep -E 'narf_b_narf|time:' || true
  for _ in $(seq "$REPEAT"); do
    "$PCL" narf "$OUT/organized.pcd" "$OUT/kp.pcd" -organized 1 -support "$s" -fx 525 -fy 525 -cx 320 -cy 240 \
      | tail -n 1 >>"$OUT/pcl_$s.jsonl"
  done
done
echo "load after the peer runs: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$CRIT" "$OUT" <<'PY'
import json, os, statistics, sys
crit, out = sys.argv[1], sys.argv[2]
print(f"{'support':>8} {'ours ms':>9} {'PCL ms':>9} {'PCL/ours':>9} {'PCL kp':>7}")
for s in ["0.2", "0.04"]:
    est = os.path.join(crit, "narf_b_narf", f"support_{s}", "new", "estimates.json")
    ours = json.load(open(est))["mean"]["point_estimate"] / 1e6 if os.path.exists(est) else float("nan")
    runs = [json.loads(l) for l in open(os.path.join(out, f"pcl_{s}.jsonl"))]
    pcl = statistics.median(r["core_ms"] for r in runs)
    print(f"{s:>8} {ours:9.1f} {pcl:9.1f} {pcl/ours:9.2f} {runs[0]['n_keypoints']:7d}")
PY
