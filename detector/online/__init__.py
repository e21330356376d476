"""The online runtime: the detector, its fast replay, feedback strategies, simulated
operators, the answer journal and the resumable session of ``faultbed online``.

Nothing here imports torch.
"""
