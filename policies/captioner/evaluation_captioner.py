"""Offline evaluation of a captioner: the research's Table 5.1 columns (each described feature read
back by the inverse template parser) and the COCO caption metrics (BLEU-1..4, METEOR, ROUGE-L,
CIDEr through pycocoevalcap; METEOR runs a Java program)."""

from __future__ import annotations

import contextlib
import io
from typing import Any

import numpy as np
import torch
from mmhub.envs.describe.language import FEATURE_COLUMNS as FEATURE_SLOTS
from mmhub.envs.describe.language import Description, feature_accuracy, parse

from mmhub.evaluation import evaluate_loss
from mmhub.reports import Table

FEATURE_COLUMNS = (*FEATURE_SLOTS, "object & colour", "all")  # the order `feature_accuracy` reports
COCO_COLUMNS = ("BLEU-1", "BLEU-2", "BLEU-3", "BLEU-4", "METEOR", "ROUGE-L", "CIDEr")


def generated_descriptions(policy, samples, beam: bool = True, batch_size: int = 64) -> list[str]:
    """One sentence per sample, in order."""
    sentences: list[str] = []
    for start in range(0, len(samples), batch_size):
        rows = torch.arange(start, min(start + batch_size, len(samples)))
        sentences += policy.describe_batch(samples.get_batch(rows), beam=beam)
    return sentences


def described_pairs(truths: list[str], sentences: list[str]) -> list[tuple[Description, str]]:
    """(the recorded description read back by the parser, the generated sentence) per sample."""
    pairs = []
    for truth, sentence in zip(truths, sentences, strict=True):
        described = parse(truth)
        if described is None:
            raise ValueError(f"the recorded description {truth!r} is not one the describe templates say")
        pairs.append((described, sentence))
    return pairs


def coco_metrics(truths: list[str], sentences: list[str]) -> dict[str, float]:
    """BLEU-1..4, METEOR, ROUGE-L and CIDEr of each sentence against its one reference (the
    recorded description; the sentences are lower-case words already, so no tokenizer runs)."""
    from pycocoevalcap.bleu.bleu import Bleu
    from pycocoevalcap.cider.cider import Cider
    from pycocoevalcap.meteor.meteor import Meteor
    from pycocoevalcap.rouge.rouge import Rouge

    from .processor_captioner import sentence_words

    references = {i: [" ".join(sentence_words(t))] for i, t in enumerate(truths)}
    candidates = {i: [" ".join(sentence_words(s)) or "<empty>"] for i, s in enumerate(sentences)}
    with contextlib.redirect_stdout(io.StringIO()):  # BLEU prints its counts
        bleu = Bleu(4).compute_score(references, candidates)[0]
    meteor = Meteor()
    try:
        meteor_score = meteor.compute_score(references, candidates)[0]
    finally:
        with contextlib.suppress(Exception):
            meteor.close()
    rouge = Rouge().compute_score(references, candidates)[0]
    cider = Cider().compute_score(references, candidates)[0]
    return dict(zip(COCO_COLUMNS, [*bleu, meteor_score, rouge, cider], strict=True))


def caption_metrics(policy, samples, coco: bool = True) -> dict[str, Any]:
    """Sentences for every sample (beam search), the feature table, per-task "all", the COCO
    metrics (unless `coco` is false: METEOR starts a Java process, seconds per call) and the
    teacher-forced loss."""
    sentences = generated_descriptions(policy, samples)
    pairs = described_pairs(samples.truth, sentences)
    features = feature_accuracy(pairs)
    features["parsed"] = float(np.mean([parse(s) is not None for s in sentences])) if sentences else 0.0
    by_task: dict[str, list[tuple[Description, str]]] = {}
    for pair in pairs:
        by_task.setdefault(pair[0].task, []).append(pair)
    summary = {
        **{f"features/{k}": v for k, v in features.items()},
        **{f"all/{task}": feature_accuracy(group)["all"] for task, group in sorted(by_task.items())},
        **(
            {f"coco/{k}": v for k, v in coco_metrics(samples.truth, sentences).items()}
            if coco and sentences
            else {}
        ),
        **evaluate_loss(policy, samples, policy.config.batch_size),
        "episodes": len(samples),
    }
    return {"summary": summary, "sentences": sentences}


def report_captions(found: dict[str, Any], samples, report, config) -> None:
    """The feature table, the COCO metrics and a few descriptions beside the recorded ones."""
    summary, sentences = found["summary"], found["sentences"]
    inputs = f"{config.architecture}, inputs={config.inputs}"
    report.tables.append(
        Table(
            f"Described features read back by the parser ({len(samples)} episodes; {inputs})",
            ["feature", "accuracy %"],
            [
                [c, round(100 * summary[f"features/{c}"], 1)]
                for c in (*FEATURE_COLUMNS, "parsed")
                if f"features/{c}" in summary
            ],
        )
    )
    report.tables.append(
        Table(
            "Caption metrics against the recorded description (pycocoevalcap)",
            list(COCO_COLUMNS),
            [[round(summary.get(f"coco/{c}", float("nan")), 3) for c in COCO_COLUMNS]],
        )
    )
    examples = [[i, samples.truth[i], sentences[i]] for i in range(min(12, len(samples)))]
    report.tables.append(Table("Descriptions (beam search)", ["sample", "recorded", "generated"], examples))
    report.metrics["captioner"] = summary
