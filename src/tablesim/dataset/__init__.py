"""Datasets: per-sample files and records (``sample``), COCO and BOP writers/loaders (``coco``, ``bop``),
sharded deterministic generation on processes or Ray (``generate``) and a checker (``check``)."""
