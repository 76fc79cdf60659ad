"""Built-in SITL: a simulated 3DR Solo with the thesis's attitude controllers, speaking ArduCopter MAVLink.

dynamics (3.1-3.17 plus translation, motors, wind) -> control (attitude laws, one per file; position
loop) -> sim (one vehicle's flying core) -> vehicle (ArduCopter behaviour in simulated time: guided,
gcs_failsafe, copter_params, vehicle_config) -> pacer (simulated time against the wall clock) -> mavlink
(the TCP/UDP edge: telemetry, streams, commands, targets, params, signing, camera trigger); camera and
world render the mission's synthetic site; truth logs the simulated state; study reproduces thesis
section 3.6; cli holds the parsers of `skynet sitl` and `skynet attitude-study`, whose handlers are
sitl_command and study_command. Imports only skynet/.
"""
