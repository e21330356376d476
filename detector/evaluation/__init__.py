"""Evaluation: VUS-PR, the stream of missions and its warm-up rule, the protocol of
``faultbed run``, statistics, summaries, reports, baselines and ``faultbed eval``."""
