#!/usr/bin/env bash
# Ingest throughput (issue 3's numbers: >= 80 MB/s, peak memory < 100 MB): a Nexus CSV of
# SIZE_MB (default 1024) made by repeating the demo's simulated `normal` recording with frame
# numbers running on, then dhcal-ingest-vicon on it, timed with its peak RSS. Speed is measured
# here, never in tests.
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${OUT:-out/bench}/ingest
SIZE_MB=${SIZE_MB:-1024}
mkdir -p "$OUT"
cargo build --release --locked -p dhcal-simulate -p dhcal-ingest-vicon
BIG="$OUT/vicon-${SIZE_MB}MB.csv"
if [ ! -f "$BIG" ]; then
  target/release/dhcal-simulate --truth pipelines/demo/truth.robot.json \
    --scenario pipelines/demo/scenario.json --output-dir "$OUT/seed"
  python3 - "$OUT/seed/normal/vicon.csv" "$BIG" "$SIZE_MB" <<'PY'
import sys
src, dst, size = sys.argv[1], sys.argv[2], int(sys.argv[3]) << 20
lines = open(src, "rb").read().split(b"\r\n")
head, rows = lines[:5], [l.split(b",", 1)[1] for l in lines[5:] if l]
with open(dst + ".tmp", "wb") as f:
    f.write(b"\r\n".join(head) + b"\r\n")
    frame, written = 1, 0
    while written < size:
        chunk = b"".join(b"%d,%s\r\n" % (frame + i, r) for i, r in enumerate(rows))
        f.write(chunk)
        frame += len(rows)
        written += len(chunk)
import os
os.rename(dst + ".tmp", dst)
PY
fi
bytes=$(stat -c %s "$BIG")
/usr/bin/time -f "%e %M" -o "$OUT/time.txt" target/release/dhcal-ingest-vicon --input "$BIG" --output "$OUT/mocap.mcap"
read -r secs rss_kb < "$OUT/time.txt"
python3 -c "import sys; b,s,r=int(sys.argv[1]),float(sys.argv[2]),int(sys.argv[3]); print(f'ingest-vicon: {b/2**20:.0f} MB in {s:.2f} s = {b/2**20/s:.0f} MB/s, peak RSS {r/1024:.1f} MB (targets: >= 80 MB/s, < 100 MB)')" "$bytes" "$secs" "$rss_kb" | tee "$OUT/report.txt"

# The other readers, side by side with the Nexus path: C3D and ROS 2 MCAP throughput of the
# dhcal-core readers on generated files (their throughput tests, run only from here).
for t in formats_nexus formats_c3d formats_ros2; do
  cargo test --release --locked -p dhcal-core --test "$t" -- --ignored --nocapture throughput 2>&1 \
    | grep -E "MB/s" | tee -a "$OUT/report.txt"
done
