"""The markdown table of experiments/decoding/run.sh's rows.jsonl: one line per split and
decoding, the human row of each split first. Times stay in rows.jsonl (`seconds`, `load`): a
rerun that finds a decoding finished times only its check."""
import json
import sys

rows = [json.loads(line) for line in open(sys.argv[1])]


def pct(x):
    return "-" if x is None else f"{100 * x:.1f}"


def opt(x, fmt="{:.3f}"):
    return "-" if x is None else fmt.format(x)


head = ("| split | decoding | CIDEr-D | distinct/item % | distinct/path % | top-20 % | opening % "
        "| repeated % | unknown % | garbled % | over-produced % | off-path | recitation |")
print(head)
print("|---|---|" + "---:|" * 11)
for split in ["selection", "val_unseen"]:
    mine = [r for r in rows if r["split"] == split]
    if not mine:
        continue
    h = mine[0]["human"]
    print(f"| {split} | human (first reference) | - | {pct(h['distinct_per_item'])} | "
          f"{pct(h['distinct_per_path'])} | {pct(h['top20_share'])} | {pct(h['opening_share'])} | "
          f"{pct(h['repeated'])} | {pct(h['unknown'])} | {pct(h['garbled'])} | "
          f"{pct(h['over_produced'])} | - | - |")
    for r in mine:
        t = r["text"]
        print(f"| {split} | {r['name']} | {r['cider_d']:.3f} | {pct(t['distinct_per_item'])} | "
              f"{pct(t['distinct_per_path'])} | {pct(t['top20_share'])} | {pct(t['opening_share'])} | "
              f"{pct(t['repeated'])} | {pct(t['unknown'])} | {pct(t['garbled'])} | "
              f"{pct(t['over_produced'])} | {opt(r.get('off_path'))} | {opt(r.get('recitation'))} |")
