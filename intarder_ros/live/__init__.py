"""The live view: the graph's signals on a Foxglove WebSocket server (doc/live.md), and the bag
commands that use it (cli.py: `intarder bag play`, also plain, and `intarder bag preview`).

May import: bags/, sim/, models/, topics and the base modules.
"""
