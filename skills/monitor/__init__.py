"""Views of a running or finished tree in the tools people already use: Groot2's live monitor (``groot2``, needs the
``monitor`` extra: pyzmq, msgpack) and its file-logger format for offline replay (``btlog``). See docs/trees.md.

The JSONL tick log stays the record of truth; these modules only translate it, or the live tree, into BT.CPP's
formats. ``status`` holds the one mapping from py_trees statuses to BT.CPP's, shared by both, by the Rerun
recorder (``rrd``) and by the web monitor (``web``: the tree, camera, trajectories and report in a browser).
"""
