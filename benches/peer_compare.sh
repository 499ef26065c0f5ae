#!/usr/bin/env bash
# Speed of Pomona against its peers on the same inputs in the same sitting: voxel grid, SOR and
# normals against Open3D 0.20 with 2 threads (issue 2 item 8); FPFH against Open3D 0.20 with
# 2 threads and PCL RegionGrowingRGB (pcl_extra rgbgrow, single-threaded PCL) against ours on 2
# threads (issue 4 item 7).
#
#   bash benches/peer_compare.sh            # criterion benches, then the peers, then a table
#   SKIP_BENCH=1 bash benches/peer_compare.sh   # reuse the last criterion results
#   ONLY=issue4 bash benches/peer_compare.sh    # FPFH and region growing only
#   ONLY=issue2 bash benches/peer_compare.sh    # voxel, SOR, normals only
#   ONLY=issue7 bash benches/peer_compare.sh    # fruit spheres only
#   REPEAT=3 PCL_REPEAT=2 ...                   # peer repetitions (PCL's defaults to REPEAT)
# CARGO_TARGET_DIR is honoured (criterion results and bench inputs are read from there).
#
# FPFH: radius 25 mm (pure radius search, Open3D KDTreeSearchParamRadius) on every point of the
# 259,847-point Kinect cloud ../shared/oracles/b_rgbgrow/input_finite.ply with normals
# Hybrid(0.01, 30); the fpfh bench writes that cloud with its normals to
# $CARGO_TARGET_DIR/bench_data/fpfh_bench_cloud.ply (target/ when unset) and both sides time
# index build + FPFH.
# Region growing: the PCL tutorial parameters (dist 10, point colour 6, region colour 5, k 30,
# min 600) on the same cloud; both sides time search-tree build + growth + merging (PCL's
# core_ms, TicToc around extract()).
#
# Fruit spheres (issue 7 item 6): the sphere bench's orchard scan (191,518 points, 53 apple
# clusters), every apple fitted as `pomona fruits --model` fits it (criterion
# orchard_every_apple_truth_clusters: multi-sphere RANSAC, line-of-sight test, ray-weighted
# sphere and spheroid refits, the scan-prior pass) against PCL SACSegmentation SPHERE with
# coefficient optimisation, one sphere per cluster (pcl_extra sphere, tau 5 mm, r 25-60 mm,
# 1000 iterations, single-threaded), its core_ms summed over the clusters the bench writes to
# $CARGO_TARGET_DIR/bench_data/orchard_clusters. PCL does less work per cluster.
# PCL_EXTRA overrides the pcl_extra path (e.g. a copy built elsewhere with its build.sh).
#
# Inputs: ../shared/data/real/Open3D/examples/test_data/fragment.pcd (113,662 points) and the
# synthetic 1M-point cloud the bench writes to target/bench_data/cloud_1m.ply.
# Parameters: voxel 0.01; SOR Open3D nb_neighbors 21 / std 2 (= our k 20 excluding the point);
# normals KNN(30), no orientation (Open3D reports orientation separately).
# Needs the peers installed: bash ../shared/peers/install.sh --no-extra
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
# Criterion results and bench inputs live in cargo's target directory.
TGT=${CARGO_TARGET_DIR:-$ROOT/target}
case "$TGT" in /*) ;; *) TGT="$ROOT/$TGT" ;; esac
export CARGO_TARGET_DIR="$TGT"
PEERS="$ROOT/../shared/peers"
FRAG="$ROOT/../shared/data/real/Open3D/examples/test_data/fragment.pcd"
BIG="$TGT/bench_data/cloud_1m.ply"
[[ -f "$BIG" ]] || BIG="$ROOT/target/bench_data/cloud_1m.ply"
REPEAT=${REPEAT:-5}
PCL_REPEAT=${PCL_REPEAT:-$REPEAT}   # PCL RegionGrowingRGB takes tens of seconds per run
# Criterion: short runs (a 259k-point FPFH or region growing takes seconds per iteration).
CRIT_ARGS=(--noplot --warm-up-time 1 --measurement-time 3 --sample-size 10)
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
ONLY=${ONLY:-all}

if [[ "$ONLY" == issue7 || "$ONLY" == all ]]; then
    PCLX=${PCL_EXTRA:-$PEERS/pcl_extra/pcl_extra}
    [[ -x "$PCLX" ]] || { echo "missing $PCLX (bash ../shared/peers/pcl_extra/build.sh)" >&2; exit 1; }
    if [[ -z "${SKIP_BENCH:-}" ]]; then
        echo "load before our bench: $(cut -d' ' -f1-3 /proc/loadavg)"
        cargo bench --bench sphere -- "${CRIT_ARGS[@]}" orchard_every_apple_truth 2>&1 | grep -E 'ms wall|wrote|time:' || true
    fi
    CL="$TGT/bench_data/orchard_clusters"
    [[ -d "$CL" ]] || { echo "missing $CL (run the sphere bench first)" >&2; exit 1; }
    echo "load before PCL: $(cut -d' ' -f1-3 /proc/loadavg)"
    for _ in $(seq "$REPEAT"); do
        for f in "$CL"/c*.pcd; do
            "$PCLX" sphere "$f" -thresh 0.005 -rmin 0.025 -rmax 0.06 -max_it 1000
        done | python3 -c 'import json,sys; print(sum(json.loads(l)["core_ms"] for l in sys.stdin if l.strip()))' >>"$OUT/sphere.txt"
    done
    python3 - "$TGT/criterion" "$OUT" "$CL" <<'EOF'
import glob, json, os, statistics, sys
crit, out, cl = sys.argv[1:4]
ours = json.load(open(os.path.join(crit, "orchard_every_apple_truth_clusters", "new", "estimates.json")))["median"]["point_estimate"] / 1e6
sums = [float(l) for l in open(os.path.join(out, "sphere.txt")) if l.strip()]
t = statistics.median(sums)
n = len(glob.glob(os.path.join(cl, "c*.pcd")))
print(f"{'benchmark':44} {'pomona ms':>10} {'peer ms':>10} {'peer/pomona':>12}")
print(f"{'every apple fitted, orchard seed-9 scan':44} {ours:10.1f} {t:10.1f} {t / ours:12.2f}  PCL 1.13 SAC sphere, 1 per cluster x {n}, 1 thread, median of {len(sums)}")
EOF
fi
[[ "$ONLY" == issue7 ]] && exit 0

if [[ "$ONLY" != issue2 ]]; then
    KINECT="$ROOT/../shared/oracles/b_rgbgrow/input_finite.ply"
    FPFH_IN="$TGT/bench_data/fpfh_bench_cloud.ply"
    if [[ -z "${SKIP_BENCH:-}" ]]; then
        echo "load before our benches: $(cut -d' ' -f1-3 /proc/loadavg)"
        cargo bench --bench fpfh -- "${CRIT_ARGS[@]}" 'fpfh_kinect_259k_r25mm/index' 2>&1 | grep -E '^fpfh|time:' || true
        cargo bench --bench segment -- "${CRIT_ARGS[@]}" 'region_growing_rgb_tutorial' 2>&1 | grep -E '^segment|time:' || true
    fi
    [[ -f "$FPFH_IN" ]] || { echo "missing $FPFH_IN (run the fpfh bench first)" >&2; exit 1; }
    python3 "$PEERS/o3d_fpfh.py" "$FPFH_IN" --radius 0.025 --max-nn 0 --threads 2 --repeat "$REPEAT" \
        | tail -n 1 >"$OUT/fpfh.json"
    pcl_ply2pcd -format 1 "$KINECT" "$OUT/kinect.pcd" >/dev/null 2>&1
    for _ in $(seq "$PCL_REPEAT"); do
        "${PCL_EXTRA:-$PEERS/pcl_extra/pcl_extra}" rgbgrow "$OUT/kinect.pcd" "$OUT/rg_out.pcd" -dist 10 -pcolor 6 \
            -rcolor 5 -k 30 -min 600 | tail -n 1 >>"$OUT/rgbgrow.jsonl"
    done
    echo "load after the peer runs: $(cut -d' ' -f1-3 /proc/loadavg)"
    python3 - "$TGT/criterion" "$OUT" <<'EOF'
import glob, json, os, statistics, sys
crit, out = sys.argv[1], sys.argv[2]
def ours(group, prefix):
    hits = [d for d in glob.glob(os.path.join(crit, group, "*")) if os.path.basename(d).startswith(prefix)]
    est = [os.path.join(d, "new", "estimates.json") for d in hits]
    est = [e for e in est if os.path.exists(e)]
    return json.load(open(est[0]))["median"]["point_estimate"] / 1e6 if est else None
print(f"{'benchmark':44} {'pomona ms':>10} {'peer ms':>10} {'peer/pomona':>12}  peer")
f = ours("fpfh_kinect_259k_r25mm", "index")
p = json.load(open(os.path.join(out, "fpfh.json")))
t = p["time_s"] * 1e3
print(f"{'fpfh kinect 259,847 pts radius 25 mm':44} {f:10.1f} {t:10.1f} {t / f:12.2f}  Open3D threads={p.get('threads')}")
r = ours("segment_259847", "region_growing_rgb_tutorial")
runs = [json.loads(l) for l in open(os.path.join(out, "rgbgrow.jsonl")) if l.strip()]
t = statistics.median(x["core_ms"] for x in runs)
print(f"{'RegionGrowingRGB kinect 259,847 pts tutorial':44} {r:10.1f} {t:10.1f} {t / r:12.2f}  PCL 1.13 pcl_extra (1 thread), median of {len(runs)}")
EOF
fi
[[ "$ONLY" == issue4 ]] && exit 0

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

python3 - "$TGT/criterion" "$OUT" <<'EOF'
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
