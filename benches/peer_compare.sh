#!/usr/bin/env bash
# Speed of Pomona's voxel grid, SOR and normals against Open3D 0.20 with 2 threads, on the same
# inputs in the same sitting (issue 2 item 8).
#
#   bash benches/peer_compare.sh            # criterion bench, then the Open3D scripts, then a table
#   SKIP_BENCH=1 bash benches/peer_compare.sh   # reuse the last criterion results
#
# Inputs: ../shared/data/real/Open3D/examples/test_data/fragment.pcd (113,662 points) and the
# synthetic 1M-point cloud the bench writes to target/bench_data/cloud_1m.ply.
# Parameters: voxel 0.01; SOR Open3D nb_neighbors 21 / std 2 (= our k 20 excluding the point);
# normals KNN(30), no orientation (Open3D reports orientation separately).
# Needs the peers installed: bash ../shared/peers/install.sh --no-extra
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
PEERS="$ROOT/../shared/peers"
FRAG="$ROOT/../shared/data/real/Open3D/examples/test_data/fragment.pcd"
BIG="$ROOT/target/bench_data/cloud_1m.ply"
REPEAT=${REPEAT:-5}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
if [[ -z "${SKIP_BENCH:-}" ]]; then
    cargo bench --bench preprocess -- --noplot 2>&1 | grep -E '^(fragment|cloud1m)/|time:' || true
fi
[[ -f "$BIG" ]] || { echo "missing $BIG (run the bench first)" >&2; exit 1; }

run_o3d() { # name input script args...
    local name=$1 input=$2 script=$3; shift 3
    python3 "$PEERS/$script" "$input" "$@" --threads 2 --repeat "$REPEAT" | tail -n 1 >"$OUT/$name.json"
}
for pair in "fragment:$FRAG" "cloud1m:$BIG"; do
    g=${pair%%:*}; f=${pair#*:}
    [[ -f "$f" ]] || { echo "skip $g: $f absent" >&2; continue; }
    run_o3d "$g-voxel_0.01" "$f" o3d_voxel.py --voxel 0.01
    run_o3d "$g-sor_nb21" "$f" o3d_sor.py --nb-neighbors 21 --std-ratio 2.0
    run_o3d "$g-normals_knn30" "$f" o3d_normals.py --knn 30 --orient ''
done
echo "load after the Open3D runs: $(cut -d' ' -f1-3 /proc/loadavg)"

python3 - "$ROOT/target/criterion" "$OUT" <<'EOF'
import json, os, sys
crit, out = sys.argv[1], sys.argv[2]
print(f"{'benchmark':28} {'pomona ms':>10} {'open3d ms':>10} {'open3d/pomona':>14}  open3d threads")
for g in ["fragment", "cloud1m"]:
    for b in ["voxel_0.01", "sor_nb21", "normals_knn30"]:
        est = os.path.join(crit, g, b, "new", "estimates.json")
        peer = os.path.join(out, f"{g}-{b}.json")
        if not (os.path.exists(est) and os.path.exists(peer)):
            print(f"{g}/{b:22} missing"); continue
        ours = json.load(open(est))["median"]["point_estimate"] / 1e6
        p = json.load(open(peer))
        theirs = p["time_s"] * 1e3
        print(f"{g + '/' + b:28} {ours:10.2f} {theirs:10.2f} {theirs / ours:14.2f}  {p.get('threads')}")
EOF
