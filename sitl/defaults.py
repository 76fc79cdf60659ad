"""Defaults shared by the ``skynet sitl`` parser and the simulation (no imports: ``skynet --help`` reads it)."""

#: ArduPilot SITL's default home (CMAC): latitude, longitude (deg), altitude AMSL (m), heading (deg)
DEFAULT_HOME = "-35.363261,149.165230,584,0"
#: The geoid separation N: about right near Sydney, where the example missions are, m
DEFAULT_GEOID_SEPARATION_M = 22.0
#: The SITL camera's image size, px (the real GoPro's is 4000 x 3000)
DEMO_RESOLUTION = (640, 480)
