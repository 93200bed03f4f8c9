"""Evaluation: GT export per protocol, batched prediction from a checkpoint, per-frame rows, summaries.

The stages (``export-gt``, ``evaluate-depth``, ``evaluate-flow``) compose these modules:
``gt_frames`` / ``gt_load`` (which frames, their GT and masks), ``gt_entry`` (reading an export-gt
entry), ``trained`` (a train entry's checkpoint, working size and seed), ``models`` (the predictors
compared), ``depth_rows`` / ``flow_rows`` (per-frame rows), ``summary`` (dataset figures).
"""
