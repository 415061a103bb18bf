"""Live views: rerun logging of the twin (sim and observed) and its recordings
(:mod:`.rerun_log`), and the one palette every picture of the twin colours by
(:mod:`.palette`)."""
