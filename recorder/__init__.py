"""Recorder: the sources that feed a log (live cameras, video ingest) and `legnav record`;
the writer itself is the log core's (`legnav.log.LogWriter`)."""
