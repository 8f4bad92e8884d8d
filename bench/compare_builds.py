"""Two builds of the library side by side: each detector's whole pipeline per frame at
1080p NV12 on one thread, through the C API, in one process, rounds alternating between
the builds; the minimum over the rounds of each round's median.

    python3 bench/compare_builds.py before=/path/to/old/libmaritime_roi.so \
        after=target/release/libmaritime_roi.so [--rounds 6] [--runs 30]

Frames: `mroi synth` at 1920x1080 (target/release/mroi), as bench/pipeline.py makes them.
"""
import argparse

import mroi_ctypes as mroi
import pipeline

DETECTORS = ("frame_diff", "mean_filter", "gmm", "autoencoder")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("builds", nargs="+", help="NAME=PATH of a libmaritime_roi.so")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--runs", type=int, default=30)
    args = parser.parse_args()
    libs = [(name, mroi.load(path)) for name, path in (b.split("=", 1) for b in args.builds)]
    frames = pipeline.synth_nv12(16)
    runners = []
    for detector in DETECTORS:
        for name, lib in libs:
            ctx = mroi.Context(lib, pipeline.WIDTH, pipeline.HEIGHT, "nv12", detector, threads=1)
            descriptors = [mroi.nv12_frame(y, uv) for y, uv in frames]
            state = {"i": 0}

            def push(ctx=ctx, descriptors=descriptors, state=state):
                ctx.push(descriptors[state["i"] % len(descriptors)])
                state["i"] += 1

            for _ in range(8):  # the history, and warm caches
                push()
            runners.append((detector, name, push, ctx))
    rounds = [{(d, n): pipeline.median_ms(call, args.runs) for d, n, call, _ in runners}
              for _ in range(args.rounds)]
    first = libs[0][0]
    print("| detector | " + " | ".join(f"{name}, ms" for name, _ in libs) + " |")
    print("|---|" + "---:|" * len(libs))
    for detector in DETECTORS:
        best = {name: min(r[(detector, name)] for r in rounds) for name, _ in libs}
        cells = [f"{best[first]:.2f}"] + [f"{best[n]:.2f} ({best[n] / best[first]:.3f}x)" for n, _ in libs[1:]]
        print(f"| {detector} | " + " | ".join(cells) + " |")
    for _, _, _, ctx in runners:
        ctx.close()


if __name__ == "__main__":
    main()
