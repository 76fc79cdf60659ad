"""Built-in SITL: a simulated 3DR Solo with the thesis's attitude controllers, speaking ArduCopter MAVLink.

dynamics (3.1-3.17 plus translation, motors, wind) -> control (attitude laws, position loop) -> sim (one
vehicle's flying core) -> vehicle (ArduCopter behaviour in simulated time) -> mavlink (the TCP/UDP edge);
study reproduces thesis section 3.6; cli registers `skynet sitl` and `skynet attitude-study`.
"""
