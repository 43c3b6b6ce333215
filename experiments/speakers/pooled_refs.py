"""REVERIE references pooled by path: {id: every instruction of the item's path_id}, so that one
candidate per REVERIE `id` is scored as papers that group references by `path_id` score it
(human BLEU-1 rises from 0.586 to 0.757 that way). Standard library only.
Usage: python3 pooled_refs.py REVERIE_val_unseen.json > refs.json"""
import json
import sys

items = json.load(open(sys.argv[1]))
by_path = {}
for it in items:
    by_path.setdefault(it["path_id"], []).extend(
        " ".join(s.replace("\r", " ").replace("\n", " ").split()) for s in it["instructions"])
json.dump({it["id"]: by_path[it["path_id"]] for it in items}, sys.stdout, indent=0)
