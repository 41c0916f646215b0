"""Private: how legnav drives rerun. `native` is the one contact with rerun's native bindings
(`rerun_bindings`); the rest map log messages to rerun columns and rows (`mapping.LogStreamer`
message by message, `spans.SpanMapper` a span of small topics at once in numpy, handing back to
the streamer where a window is irregular), build the blueprint and the camera views. The public
API is replay/rerun_replay.py (what to replay) and replay/rerun_sinks.py (where to)."""
