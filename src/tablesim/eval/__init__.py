"""Evaluation: pose, segmentation and tracking metrics (``tablesim.eval.metrics``) and the reports built on them.

Import the metrics module directly (``from tablesim.eval import metrics``); this package file stays empty of
imports so that loading one evaluation module never pulls in the others.
"""
