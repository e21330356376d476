"""The pipeline of ``faultbed run``: its config and presets, the stage cache, the
generation engine, corpora and datasets (with their suites)."""
