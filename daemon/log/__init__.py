"""Reading rths MCAP logs: a streaming reader (:mod:`daemon.log.reader`), summary statistics
computed in one pass (:mod:`daemon.log.summary`) and recovery of a cut log
(:mod:`daemon.log.recover`). Memory stays flat in the length of the log."""
