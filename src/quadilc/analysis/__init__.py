"""Figures a controls reviewer asks for: linearized loops, margins, bandwidths, responses.

Sits below ``report/`` and above ``sim/``, ``control/``, ``plant/`` and ``learning/``;
imports nothing from ``experiments/`` or ``report/`` (docs/review-figures.md).
"""
