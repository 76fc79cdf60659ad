"""The one-machine launcher (``skynet loopback``) and the run report (``skynet report``).

Like ``bench/``, this package may import every process package: it starts
them all and reads all their logs.
"""
