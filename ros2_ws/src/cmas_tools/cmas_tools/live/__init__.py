"""The live view of a run (Foxglove WebSocket)."""
