"""The documented exit codes (README), apart from :mod:`harness.results` so that the command line's parser
and ``harness --help`` load without numpy (:mod:`harness.results` re-exports them; its :func:`exit_code`
chooses among them)."""

EXIT_PASS, EXIT_FAIL, EXIT_INPUT, EXIT_STALE = 0, 1, 2, 3
EXIT_INTERNAL, EXIT_INTERRUPTED = 4, 130
"""Every scene passes; a scene fails its gate (or passes against its ``[expect]``), or the stiff stage leaves
its thresholds; bad input (a ``--dask`` cluster that cannot do the work too) or a missing, unreadable, invalid
or untrustworthy reference; a stale reference; a bug of the harness; interrupted by SIGINT or SIGTERM (130, as
shells report SIGINT)."""
