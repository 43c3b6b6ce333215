"""Prints the ROC-AUC table of one critic run (experiments/critic/NAME/*_eval.json): the
critic per negative kind beside the two rules with no learning, and writes it as table.md."""
import json
import pathlib
import sys

out = pathlib.Path(sys.argv[1])
rows = []
for split in ["val_seen", "val_unseen"]:
    path = out / f"{split}_eval.json"
    if not path.exists():
        continue
    r = json.loads(path.read_text())
    rows.append(f"\n**{split}** ({r['positives']} items; real accepted {r.get('accepted', 0):.3f}, "
                f"mean AUC {r.get('mean_auc', 0):.3f}, {r['cut']} cut)\n")
    rows.append("| negative kind | pairs | critic AUC | rejected | rule: shown share | rule: names goal |")
    rows.append("|---|---:|---:|---:|---:|---:|")
    for kind, k in r["kinds"].items():
        goal = k.get("auc_rule_names_goal")
        rows.append(
            f"| {kind} | {k['negatives']} | {k.get('auc', float('nan')):.3f} | "
            f"{k.get('rejected', float('nan')):.3f} | {k['auc_rule_shown_share']:.3f} | "
            + (f"{goal:.3f} |" if goal is not None else "- |")
        )
text = "\n".join(rows).strip() + "\n"
(out / "table.md").write_text(text)
print(text)
