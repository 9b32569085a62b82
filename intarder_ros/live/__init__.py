"""The live view: the graph\x27s signals on a Foxglove WebSocket server (doc/live.md)."""
