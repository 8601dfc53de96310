#!/usr/bin/env python3
"""Write a large Vicon Nexus CSV (Trajectories section, CRLF, mm, 9 markers, gaps) for the ingest
benchmark: `nexus_gen.py OUT.csv SIZE_MB`. Deterministic; numbers vary per row so the parser does
real work, and about 1 % of the cells are gaps."""
import random
import sys


def main():
    out, size_mb = sys.argv[1], float(sys.argv[2])
    markers = [f"Table:T{i}" for i in range(1, 5)] + [f"Robot:B{i}" for i in range(1, 5)] + ["Robot:TCP"]
    rng = random.Random(20261212)
    # A pool of distinct rows (the frame numbers still differ on every line).
    pool = []
    for _ in range(4096):
        cells = []
        for _m in markers:
            if rng.random() < 0.01:
                cells += ["", "", ""]
            else:
                cells += [f"{rng.uniform(-2000, 2000):.6f}" for _ in range(3)]
        pool.append(",".join(cells))
    target = int(size_mb * 1e6)
    with open(out, "w", newline="") as f:
        head = ["Trajectories", "100", ",," + ",,,".join(markers) + ",,",
                "Frame,Sub Frame," + ",".join(["X,Y,Z"] * len(markers)),
                ",," + ",".join(["mm"] * (3 * len(markers)))]
        written = 0
        for line in head:
            f.write(line + "\r\n")
            written += len(line) + 2
        frame = 1
        buf = []
        while written < target:
            line = f"{frame},0,{pool[frame % 4096]}\r\n"
            buf.append(line)
            written += len(line)
            frame += 1
            if len(buf) == 10000:
                f.write("".join(buf))
                buf.clear()
        f.write("".join(buf))
    print(f"{out}: {written / 1e6:.0f} MB, {frame - 1} frames, {len(markers)} markers")


if __name__ == "__main__":
    main()
