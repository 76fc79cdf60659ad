"""The one-machine launcher (``skynet loopback``) and the run report (``skynet report``).

cli.py holds the parsers and commands.py their handlers; a run is
configs.py (every process's config from the mission), processes.py (the
child processes), run.py (:class:`~loopback.run.LoopbackRun`: start, fly,
stop) and toml_writer.py; report/ reads a run directory back. Like
``bench/``, this package may import every process package: it starts them
all and reads all their logs.
"""
