"""Scene data shipped with silenv: MJCF models and scene descriptions (JSON), no code.

``silenv.load_scene("hand")`` reads ``hand.json`` here; see ``silenv.scene`` for the description format.
"""
