"""Skill runtime: behaviour trees, mission executive and the ``qdgrasp`` command line."""
