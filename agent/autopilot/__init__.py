"""The autopilot backends: one protocol (:mod:`.base`), one subpackage per backend.

:mod:`.mavlink` (pymavlink, ArduPilot GUIDED; the default) and
:mod:`.mavsdk_backend` (MAVSDK 4.x). Nothing is imported here, so that choosing
one backend does not load the other's library.
"""
