"""The report's training sections: loss curves and epoch means (``train`` entry), and the
motion masks the run trained on (``segment`` entries over the ``shard`` entry's frames)."""

from __future__ import annotations


from jdof_pipe.cache.entry import Entry
from jdof_pipe.data.shard_entry import iter_part_frames, shard_list
from jdof_pipe.report.embed import file_img_tag
from jdof_pipe.report.page import figure_row, note, section
from jdof_pipe.report.panels import mask_panels
from jdof_pipe.report.tables import html_table
from jdof_pipe.segmentation.layout import load_labels
from jdof_pipe.train.metrics_log import LOSS_TERMS as TERMS
from jdof_pipe.train.summary_file import read_train_summary


def training_section(entry: Entry) -> str:
    """Loss curves (the trainer's ``curves.png``), first / final epoch means of the loss terms and the
    loss probe's initial / final values (``jdof_pipe.train.probe``) when the run recorded them."""
    s = read_train_summary(entry) or {}
    body = [note(f"method {s.get('method', '?')}, {s.get('epochs', '?')} epochs, {s.get('steps', '?')} steps; "
                 f"train entry {entry.key}.")]
    curves = entry.file("curves.png")
    body.append(file_img_tag(curves, "loss curves") if curves.is_file() else note("no curves.png in the train entry"))
    epochs = [(label, s.get(k) or {}) for label, k in (("first epoch", "first_epoch"), ("final epoch", "final_epoch"))]
    terms = [t for t in TERMS if any(t in e for _, e in epochs)]
    if terms:
        rows = [(label, [f"<td>{e[t]:.4f}</td>" if t in e else "<td>&ndash;</td>" for t in terms])
                for label, e in epochs]
        body.append(html_table(["epoch mean"] + list(terms), rows))
    probe = s.get("probe") or {}
    if probe.get("initial") and probe.get("final"):
        body.append(note(f"loss probe: the same {probe.get('samples')} samples with the first masks (segment entry "
                         f"{probe.get('mask_entry')}), scored by the initial and the final networks."))
        terms = [t for t in TERMS if probe["initial"].get(t) or probe["final"].get(t)]
        rows = [(label, [f"<td>{probe[k][t]:.4f}</td>" for t in terms])
                for label, k in (("initial nets", "initial"), ("final nets", "final"))]
        body.append(html_table(["probe"] + terms, rows))
    return section("Training", "".join(body))


def _latest_refresh(train: Entry | None) -> Entry | None:
    if train is None:
        return None
    produced = [key for stage, key in (read_train_summary(train) or {}).get("produces", []) if stage == "segment"]
    if not produced:
        return None
    entry = Entry(train.root, "segment", produced[-1])
    return entry if entry.is_complete() else None


def masks_section(segment: Entry, shards: Entry, train: Entry | None, max_samples: int) -> str:
    """The first training samples with their first masks and the latest refreshed ones."""
    latest = _latest_refresh(train)
    parts = shard_list(shards)
    body = [note(f"motion segmentation of the training frames: first masks from segment entry {segment.key}"
                 + (f", latest refresh {latest.key}" if latest else ", no refresh recorded") + ".")]
    if parts and max_samples > 0:
        part = parts[0]["part"]
        first = load_labels(segment, part)
        refreshed = load_labels(latest, part) if latest is not None else {}
        for i, sample in enumerate(iter_part_frames(shards, part)):
            if i >= max_samples:
                break
            key = sample["key"]
            if key in first:
                body.append(figure_row(key, mask_panels(sample["cur"], first[key], refreshed.get(key))))
    return section("Motion masks", "".join(body))
