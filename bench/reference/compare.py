#!/usr/bin/env python3
"""The paper preset's whole 1M-step run, ours against the reference's computations, on this CPU.

Each round times the reference's parts (reference_parts.py, PyTorch) and then ours (the
project's Google benchmarks), so that both sides see the same minutes of a VM whose speed
drifts; each round's parts are then summed over the paper schedule into hours per phase. A
step of the SAC phase is its update, a 224 px render, the step's reward, the action and the
env step (ours also compresses the frame); relabelling and fits are counted per frame and per
segment at the benchmarks' batch sizes (our relabelling as the loop runs it: BM_Relabel decodes
the stored frames and rates them, computing only what differs from the episode's first frame,
with the same rewards; on its expert frames, 9 in 10 of which show the arm; our step rewards are
counted without that, at BM_Inference's cost). Each side takes its faster thread count per part. The
reference renders as the scene XML says (shadows, multisampling: BM_Render/full), ours fast.

  /usr/bin/python3 bench/reference/compare.py [--rounds 2] [--build build]

Needs python3-torch (apt-get install python3-torch) and a built tree. Takes ~5 minutes a round.
"""
import argparse
import json
import os
import re
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
KEEP_FREED_MEMORY = ("glibc.malloc.mmap_max=0:glibc.malloc.trim_threshold=4294967295:"
                     "glibc.malloc.top_pad=67108864:glibc.malloc.arena_max=1")


def paper_schedule(steps=1_000_000, seed_steps=1_000, unsup_steps=9_000, interval=5_000, per_session=50,
                   budget=10_000, buffer=200_000, passes=10):
    """Work of the paper preset's run: steps per phase, relabelled frames, fitted segment-passes."""
    sessions = [t for t in range(seed_steps + unsup_steps, steps + 1, interval)][: budget // per_session]
    return {
        "sac_steps": steps - seed_steps - unsup_steps,
        "pebble_steps": unsup_steps,
        "relabel_frames": sum(min(t, buffer) for t in sessions),
        "fit_segments": passes * sum(per_session * (k + 1) for k in range(len(sessions))),
    }


def reference_parts(threads):
    out = subprocess.run([sys.executable, os.path.join(HERE, "reference_parts.py"), "--threads", str(threads)],
                         env=dict(os.environ, GLIBC_TUNABLES=KEEP_FREED_MEMORY), check=True,
                         capture_output=True, text=True).stdout
    return {m.group(1): float(m.group(2)) for m in re.finditer(r"^(\w+)\s+median\s+([\d.]+) ms", out, re.M)}


def our_benchmarks(binary, pattern):
    out = subprocess.run([binary, "--benchmark_filter=" + pattern, "--benchmark_format=json",
                          "--benchmark_repetitions=3", "--benchmark_report_aggregates_only=true"],
                         check=True, capture_output=True, text=True).stdout
    to_ms = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}
    return {b["run_name"]: b["real_time"] * to_ms[b["time_unit"]]
            for b in json.loads(out)["benchmarks"] if b.get("aggregate_name") == "median"}


def pick(times, *patterns):
    """The fastest of the benchmarks whose names match any pattern (the better thread count)."""
    found = [t for name, t in times.items() if any(re.fullmatch(p, name) for p in patterns)]
    if not found:
        raise SystemExit(f"no benchmark matched {patterns}: is the build complete?")
    return min(found)


def has_native_bf16():
    with open("/proc/cpuinfo") as f:
        return "avx512_bf16" in f.read()


def one_round(build, bf16):
    ref = [reference_parts(t) for t in (1, 2)]
    best = {name: min(r[name] for r in ref) for name in ref[0]}
    ours = {}
    for binary, pattern in [
        ("rl/bench_rl", "BM_SacUpdate/omp:./blas:1|BM_StateEntropyUpdate/omp:1/stored:10000/blas:1|"
                        "BM_StateEntropyUpdate/omp:2/stored:10000/blas:2|BM_Act/threads:1"),
        ("reward/bench_reward", f"BM_Inference/threads:./batch:256/bf16:{int(bf16)}|BM_FitStep/threads:./bf16:0"),
        ("env/bench_env", "BM_Render/(fast|full)/0/|BM_EnvStep/0/0"),
        ("train/bench_train", f"BM_CompressFrame|BM_Relabel/threads:./bf16:{int(bf16)}/reference:1"),
    ]:
        ours.update(our_benchmarks(os.path.join(build, "bench", binary), pattern))
    render_full, render_fast = pick(ours, r"BM_Render/full/0/./real_time"), pick(ours, r"BM_Render/fast/0/./real_time")
    env_step = pick(ours, r"BM_EnvStep/0/0")
    frame_reward = pick(ours, r"BM_Inference/threads:./batch:256/.*") / 256
    sac = pick(ours, r"BM_SacUpdate/.*")
    entropy = pick(ours, r"BM_StateEntropyUpdate/.*")
    ours_step = render_fast + frame_reward + pick(ours, r"BM_CompressFrame") + pick(ours, r"BM_Act/.*") + env_step
    ref_step = render_full + best["infer_1"] + best["act"] + env_step
    w = paper_schedule()
    hours = lambda ms, count: ms * count / 3.6e6
    return {
        "SAC steps": (hours(best["sac_update"] + ref_step, w["sac_steps"]), hours(sac + ours_step, w["sac_steps"])),
        "PEBBLE steps": (hours(best["entropy_update"] + ref_step, w["pebble_steps"]),
                         hours(entropy + ours_step, w["pebble_steps"])),
        "relabelling": (hours(best["infer_256"] / 256, w["relabel_frames"]),
                        hours(pick(ours, r"BM_Relabel/.*") / 2048, w["relabel_frames"])),
        "fits": (hours(best["fit_step"] / 512, w["fit_segments"]),
                 hours(pick(ours, r"BM_FitStep/.*") / 512, w["fit_segments"])),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--build", default=os.path.join(HERE, "..", "..", "build"))
    args = parser.parse_args()
    bf16 = has_native_bf16()
    w = paper_schedule()
    print(f"paper schedule: {w['sac_steps']:,} SAC steps, {w['pebble_steps']:,} PEBBLE steps (at 10,000 states), "
          f"{w['relabel_frames']:,} relabelled frames, {w['fit_segments']:,} segment-passes of fits; "
          f"our inference in {'bf16' if bf16 else 'fp32'} (reward_infer_precision=auto)")
    for r in range(args.rounds):
        phases = one_round(args.build, bf16)
        ref_total, our_total = (sum(p[i] for p in phases.values()) for i in (0, 1))
        print(f"round {r + 1}: " + ", ".join(f"{k} {v[0]:.1f} / {v[1]:.1f} h" for k, v in phases.items())
              + f"; whole run: reference {ref_total:.1f} h, ours {our_total:.1f} h, {ref_total / our_total:.2f}x")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
