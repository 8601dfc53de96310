#!/usr/bin/env bash
# `make bench`: dhcal against the scipy peer, side by side in one run on identical points.
#  1. the peer (../shared/peers, or PEERS=dir) makes the seeded data sets and times SLSQP / trf;
#  2. criterion times dhcal's kinematics and fits in-process on the peer's own points;
#  3. the whole dhcal-fit process (start, read, fit, write) is timed at N = 10 000 and 100 000,
#     with its peak memory;
#  4. compare.py writes out/bench/report.md with the ratios and E against the peer's E_ref.
# Speed is only ever measured here, never in tests.
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${OUT:-out/bench}
PEERS=${PEERS:-../shared/peers}
mkdir -p "$OUT"
cargo build --release --locked -p dhcal-fit
if [ ! -f "$PEERS/peer_fit.py" ]; then
  echo "bench: the scipy peer is not at $PEERS; running dhcal's own benchmarks only" >&2
  cargo bench --locked -p dhcal-core -p dhcal-fit
  exit 0
fi
if ! python3 -c 'import numpy, scipy' 2>/dev/null; then
  echo "bench: the scipy peer needs numpy and scipy; installing them with pip (python3 -m pip install numpy scipy)" >&2
  python3 -m pip install --quiet numpy scipy
fi
if [ ! -f "$OUT/obs/cal_box_100000.observations.json" ]; then
  python3 "$PEERS/scipy_fit.py" --sizes 33,1000 --repeats 5 --dump-data "$OUT/data" \
    --json "$OUT/scipy_small.json" > "$OUT/scipy_small.log"
  python3 "$PEERS/scipy_fit.py" --sizes 10000,100000 --repeats 1 --slsqp-max-n 100000 \
    --reference-max-n 100000 --dump-data "$OUT/data" --dump-max-n 100000 \
    --json "$OUT/scipy_large.json" > "$OUT/scipy_large.log"
  python3 "$PEERS/csv_to_observations.py" "$OUT"/data/*.csv --output-dir "$OUT/obs" > /dev/null
fi
for s in board box; do
  for n in 33 1000; do
    python3 "$PEERS/peer_fit.py" --robot "$PEERS/paper_robot.json" \
      --observations "$OUT/obs/cal_${s}_${n}.observations.json" \
      --verify "$OUT/obs/verify_${s}_2000.observations.json" \
      --json "$OUT/peer_${s}_${n}.json" > /dev/null 2>&1
  done
done
# Absolute: cargo runs each bench from its package folder.
DHCAL_BENCH_DATA="$(cd "$OUT/obs" && pwd)" DHCAL_BENCH_SIZES=33,1000,100000 cargo bench --locked -p dhcal-fit --bench fit
cargo bench --locked -p dhcal-core --bench kinematics
python3 pipelines/bench/compare.py --out "$OUT" --peers "$PEERS" --fit target/release/dhcal-fit
