"""Tables for docs/benchmarks.md from the JSON lines of scripts/bench/generate_bench.sh.

    python3 scripts/bench/summarize_generate.py generate_bench.jsonl

Per configuration: trajectories/s, tokens/s, padded-row waste, peak RSS, and the roofline: the
matmul-only time of the job's work (gemm_floor.py: per-row time of a decode step at that batch and
dtype, times the rows the run computed; per-position time of a prefill, times the prompt positions
prefilled, padding included) and the run's fraction of it. The per-row decode floor is taken at the
full batch, so tail steps with fewer rows are costed low: the fraction is, if anything, understated.
"""
import json
import sys


def size_of(r):
    """`paper` or `cpu`: from the width where the line has it, else from the run's item count
    (generate_bench.sh runs 400 paper-size and 1,328 or 5,000 cpu-size items)."""
    if "hidden" in r:
        return "paper" if r["hidden"] == 768 else "cpu"
    return "paper" if r.get("items") in (400, 2000) else "cpu"


def main():
    rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
    notes = [r for r in rows if "note" in r]
    floors = {}
    prefill = {}
    bandwidth = None
    for r in rows:
        if r.get("impl") != "matmuls only (torch)" and "read_gb_per_s" not in r and "ms_per_prefill" not in r:
            continue
        if "read_gb_per_s" in r:
            bandwidth = r
            continue
        size = size_of(r)
        if "ms_per_prefill" in r:
            prefill[(size, r["dtype"])] = r["ms_per_prefill"] / (r["batch"] * r["prompt"])
        elif "ms_per_step" in r:
            floors[(size, r["dtype"], r["batch"])] = r["ms_per_step"] / r["batch"]
    # Prompt positions prefilled by a static batch of each size (dtype does not change them).
    static = {}
    for r in rows:
        if r.get("impl") == "aigen" and r.get("schedule") == "static":
            static[(size_of(r), r["batch"])] = r
    print("| size | impl | schedule | dtype | batch | items | traj/s | tokens/s | waste | peak RSS GB | matmul floor s | wall s | of floor |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        if r.get("impl") not in ("aigen", "hf generate") or r.get("export"):
            continue  # an --export run also writes the prompts: not timed alike
        hf = r["impl"] == "hf generate"
        size = size_of(r)
        if hf:
            cands = [v for (z, b), v in static.items() if z == size]
            src = min(cands, key=lambda v: abs(v["batch"] - r["batch"])) if cands else None
        else:
            src = r
        computed = r["generated_tokens"] / max(1e-9, 1 - r["padded_waste"])
        per_row = floors.get((size, r["dtype"], r["batch"]))
        floor = None
        if per_row is not None and src is not None and (size, r["dtype"]) in prefill:
            positions = r["items"] * src["prompt_mean"] / max(1e-9, 1 - src["prefill_padding"])
            floor = (computed * per_row + positions * prefill[(size, r["dtype"])]) / 1e3
        cells = [size, "HF generate" if hf else "aigen", "static" if hf else r["schedule"], r["dtype"],
                 str(r["batch"]), str(r["items"]), f"{r['trajectories_per_s']:.2f}",
                 f"{r['tokens_per_s']:.0f}", f"{r['padded_waste']:.1%}", f"{r['peak_rss_gb']:.2f}",
                 f"{floor:.1f}" if floor else "-", f"{r['wall_s']:.1f}",
                 f"{floor / r['wall_s']:.0%}" if floor else "-"]
        print("| " + " | ".join(cells) + " |")
    print()
    for (size, dtype, b), v in sorted(floors.items()):
        print(f"- decode-step matmul floor, {size} {dtype} batch {b}: {v * b:.2f} ms/step ({v * 1e3:.1f} us per row)")
    for (size, dtype), v in sorted(prefill.items()):
        print(f"- prefill matmul floor, {size} {dtype}: {v * 1e3:.1f} us per prompt position")
    if bandwidth:
        print(f"- memory bandwidth: read {bandwidth['read_gb_per_s']:.1f} GB/s, copy {bandwidth['copy_gb_per_s']:.1f} GB/s")
    for n in notes:
        print(f"- {n['note']}: load average {n['load'][0]:.2f} / {n['load'][1]:.2f} / {n['load'][2]:.2f}")


if __name__ == "__main__":
    main()
