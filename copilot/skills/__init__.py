"""The online skill models: sub-skill classifier, discriminators, their bundle (paper II.C, II.D).

``copilot.skills.bundle.load_bundle()`` is the entry point; it needs no part of ``trainer/``.
"""
