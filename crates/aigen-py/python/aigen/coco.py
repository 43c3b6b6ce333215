"""pycocoevalcap 1.2's scorers with the same names, call shapes and return types, computed
natively (no Java for the tokenizer, BLEU, METEOR, ROUGE-L or CIDEr-D) and giving the same
floats, corpus and per item. Migrating is changing the imports::

    from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer  ->  from aigen.coco import PTBTokenizer
    from pycocoevalcap.bleu.bleu import Bleu                        ->  from aigen.coco import Bleu
    ...

Input that pycocoevalcap asserts on (different ids in ``gts`` and ``res``, references that are
not a non-empty list, a candidate list that is not one string) raises ``ValueError`` naming the
id; a caption that is not a string names the id and the field. Empty ``gts`` and ``res``, where
pycocoevalcap returns ``nan`` (CIDEr) or ``(0.0, [])`` (METEOR), raise ``ValueError`` "nothing to
score", as ``aigen.evaluate({}, {})`` does.
"""

import json

import numpy as np

from . import _native, _sources

__all__ = ["PTBTokenizer", "Bleu", "Meteor", "Rouge", "Cider", "Spice"]


class PTBTokenizer:
    """Stanford PTBTokenizer 3.4.1 (``-preserveLines -lowerCase``) and the toolkit's punctuation
    filter. One call tokenizes every caption of the dict, as the toolkit's one Java run does
    (the last caption is lexed as the end of the input). ``\\r`` and ``\\n`` become spaces."""

    def tokenize(self, captions_for_image):
        """``{id: [{"caption": str}, ...]}`` -> ``{id: [tokenized str, ...]}``."""
        return _native.ptb_tokenize(captions_for_image)


class Bleu:
    """BLEU-1..n (n <= 4) with the toolkit's ``closest`` reference length and smoothing."""

    def __init__(self, n=4):
        if not 1 <= n <= 4:
            raise ValueError(f"Bleu(n): aigen computes BLEU-1..4, got n={n}")
        self._n = n

    def compute_score(self, gts, res, verbose=1):
        """``(corpus[n], per_item[n][len(gts)])``, Python floats; ``verbose`` prints the corpus
        statistics as the toolkit does."""
        _nonempty(gts, res, "Bleu")
        corpus, per_item, (testlen, reflen, guess, correct) = _native.bleu_scores(gts, res)
        n = self._n
        if verbose > 0:
            print({"testlen": testlen, "reflen": reflen, "guess": guess[:n], "correct": correct[:n]})
            print("ratio:", (testlen + 1e-15) / (reflen + 1e-9))
        return corpus[:n], per_item[:n]

    def method(self):
        return "Bleu"


class Meteor:
    """METEOR 1.5 (``-l en -norm``: exact, stem, synonym, paraphrase), natively. It reads the
    WordNet tables from ``meteor-1.5.jar`` and ``paraphrase-en.gz`` (``jar``, else
    ``AIGEN_METEOR_JAR``, else the installed pycocoevalcap's; ``paraphrase``, else
    ``data/paraphrase-en.gz`` beside the jar), loaded once here. ``RuntimeError`` when absent.
    The first load ever builds a binary cache of the paraphrase table (~10 s, ~190 MB in
    ``AIGEN_METEOR_CACHE`` or ``~/.cache/aigen/meteor``)."""

    def __init__(self, jar=None, paraphrase=None):
        found = _sources.meteor_jar(jar)
        if found is None:
            raise RuntimeError(
                "METEOR unavailable: meteor-1.5.jar not found (pip install pycocoevalcap==1.2, "
                "set AIGEN_METEOR_JAR, or pass Meteor(jar=...))"
            )
        self._scorer = _native.MeteorScorer(found, paraphrase)

    def compute_score(self, gts, res):
        """``(corpus, per_item)``: the jar's corpus score (from summed statistics, not the mean)
        and a list of per-item scores."""
        _nonempty(gts, res, "Meteor")
        return self._scorer.score(gts, res)

    def method(self):
        return "METEOR"


class Rouge:
    """ROUGE-L with beta = 1.2."""

    def __init__(self):
        self.beta = 1.2

    def compute_score(self, gts, res):
        """``(numpy.float64 mean, numpy array of per-item scores)``."""
        _nonempty(gts, res, "Rouge")
        return _mean_and_array(_native.rouge_l_scores(gts, res))

    def method(self):
        return "Rouge"


class Cider:
    """CIDEr-D (what the toolkit calls CIDEr): n = 4, sigma = 6, document frequencies from the
    references of the set scored."""

    def __init__(self, test=None, refs=None, n=4, sigma=6.0):
        if n != 4 or sigma != 6.0:
            raise ValueError(f"Cider: aigen computes n=4, sigma=6.0 only, got n={n}, sigma={sigma}")
        self._n = n
        self._sigma = sigma

    def compute_score(self, gts, res):
        """``(numpy.float64 mean, numpy array of per-item scores)``."""
        _nonempty(gts, res, "Cider")
        return _mean_and_array(_native.cider_d_scores(gts, res))

    def method(self):
        return "CIDEr"


class Spice:
    """SPICE through the official ``spice-1.0.jar`` (needs Java 8 and Stanford CoreNLP 3.6.0 in
    ``lib/`` beside the jar; pycocoevalcap downloads those at first use, aigen does not).
    ``RuntimeError`` at construction when they are absent."""

    def __init__(self, jar=None):
        found = _sources.spice_jar(jar)
        if found is None:
            raise RuntimeError(
                "SPICE unavailable: spice-1.0.jar not found (pip install pycocoevalcap==1.2 or "
                "pass Spice(jar=...)); it also needs lib/stanford-corenlp-3.6.0*.jar beside it"
            )
        self._jar = _native.spice_check(found)

    def compute_score(self, gts, res):
        """``(numpy.float64 mean of All.f, [per-id dict of category -> {pr, re, f, ...}])``,
        ids in sorted order, as the toolkit returns them."""
        _nonempty(gts, res, "Spice")
        sets = _native.spice_scores(self._jar, gts, res)
        by_id = {k: json.loads(s) for k, s in zip(gts, sets)}
        ids = sorted(gts.keys())
        scores = [
            {category: {k: _float(v) for k, v in values.items()} for category, values in by_id[i].items()}
            for i in ids
        ]
        average = np.mean(np.array([s["All"]["f"] for s in scores]))
        return average, scores

    def method(self):
        return "SPICE"


def _nonempty(gts, res, scorer):
    # Both empty: a mean over nothing. Other shapes are the native side's to name.
    if isinstance(gts, dict) and isinstance(res, dict) and not gts and not res:
        raise ValueError(f"{scorer}.compute_score: nothing to score: gts and res are empty")


def _mean_and_array(per_item):
    # numpy's own mean, as the toolkit takes it, so the summation order is numpy's.
    scores = np.array(per_item)
    return np.mean(scores), scores


def _float(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return np.nan
