#!/usr/bin/env python3
"""Env steps per second from Python: a single env and the vector env, with and without a
rendered frame each step. The same loop in C++ is bench/env's BM_EnvStep and BM_Render
(build/bench/env/bench_env); the difference per step is the binding's cost.

    python3 examples/bench_env.py [--task sweep-into] [--seconds 3] [--image-size 224]
"""
import argparse
import time

import numpy as np

import erlvlm


def rate(step_fn, reset_fn, seconds, per_call=1):
    """(env steps per wall second, CPU microseconds per env step, all threads)."""
    reset_fn()
    step_fn()  # first call: renderer start-up
    calls, start, cpu = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - start < seconds:
        for _ in range(50):
            step_fn()
        calls += 50
    steps = calls * per_call
    return steps / (time.perf_counter() - start), (time.process_time() - cpu) / steps * 1e6


def single(task, render, size, seconds):
    env = erlvlm.make(task, image_size=size)
    actions = np.random.default_rng(1).uniform(-1, 1, (500, 4)).astype(np.float32)
    t = [0]

    def step():
        _, _, _, truncated, _ = env.step(actions[t[0]])
        t[0] += 1
        if render:
            env.render_frame()
        if truncated:
            env.reset(seed=0)
            t[0] = 0

    return rate(step, lambda: env.reset(seed=0), seconds)


def vector(task, n, render, size, seconds):
    env = erlvlm.make_vec(task, num_envs=n, image_size=size)
    actions = np.random.default_rng(1).uniform(-1, 1, (n, 4))

    def step():
        env.step(actions)
        if render:
            env.render_frames()

    return rate(step, lambda: env.reset(seed=0), seconds, per_call=n)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="sweep-into")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--num-envs", type=int, nargs="*", default=[2, 4])
    args = parser.parse_args()
    print(f"{args.task}, frames {args.image_size}x{args.image_size}: env steps per second (wall), CPU us per step")
    for render in (False, True):
        label = "with render" if render else "no render"
        print("  single env, %-11s: %10.0f %10.1f" % (label, *single(args.task, render, args.image_size, args.seconds)))
        for n in args.num_envs:
            print("  vector x%d,  %-11s: %10.0f %10.1f" % (n, label, *vector(args.task, n, render, args.image_size, args.seconds)))


if __name__ == "__main__":
    main()
