"""Batch-1 inference timing of the PyTorch peer only (torch_ref.py's build/batch/infer, without
its training-step timing), for the same-run ratios of `zm-infer bench`.

usage: python torch_infer.py {act,diffusion} [--small] [--threads 2] [--reps 10] [--warmup 2]
prints one JSON line: arch, params, threads, median_ms, p90_ms, peak_rss_mib
"""
import argparse, json, os, resource, sys, time

sys.path.insert(0, os.environ.get("ZM_TORCH_REF_DIR", "/work/shared/ref"))
import torch  # noqa: E402
import torch_ref  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("arch", choices=["act", "diffusion"])
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    policy = torch_ref.build(a.arch, a.small).eval()
    d = torch_ref.batch(a.arch, 1, gen, False)
    for _ in range(a.warmup):
        torch_ref.infer(policy, a.arch, d, gen)
    xs = []
    for _ in range(a.reps):
        t = time.perf_counter()
        torch_ref.infer(policy, a.arch, d, gen)
        xs.append((time.perf_counter() - t) * 1e3)
    xs.sort()
    n = len(xs)
    median = xs[n // 2] if n % 2 else (xs[n // 2 - 1] + xs[n // 2]) / 2
    p90 = xs[max(0, -(-9 * n // 10) - 1)]
    print(json.dumps({
        "arch": a.arch, "small": a.small, "threads": a.threads,
        "params": sum(p.numel() for p in policy.parameters()),
        "median_ms": median, "p90_ms": p90, "min_ms": xs[0],
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }))


if __name__ == "__main__":
    main()
