"""Scoring attention policies: on annotated clips, on recorded tracks and from pixels,
with ROC AUC and multi-object-tracking metrics.

Modules: `annotations` (``stare eval --annotations``), `inputs` (checked inputs),
`scores` (per-track results and the table), `recording` (recorded tracks), `pixels` and
`pixel_features` (from video), `metrics` (ROC AUC), `mot` (MOTA, IDF1).

May import: `stare.loop` and everything below it, `stare.schemas`; never
`stare.services` (whoever reads a recording or a pipeline file hands the result in).
"""
