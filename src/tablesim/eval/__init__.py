"""Evaluation: the harness that runs the perception stages on a dataset split, the tracking protocols and the
reports. The metrics themselves live below every stage, in :mod:`tablesim.metrics`.

This package file stays empty of imports so that loading one evaluation module never pulls in the others.
"""
