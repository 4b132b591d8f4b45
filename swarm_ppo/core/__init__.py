"""Plumbing every layer uses: typed configs and their errors, the command line, atomic writes, process settings,
timing sections, statistics and the movement rule."""
