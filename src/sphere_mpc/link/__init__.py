"""The live link: MAVLink 2 wire format (``wire``), signing (``security``), UDP/serial transports
(``transport``), the SITL flight controller (``sitl``), the ground station (``ground``), the link budget
(``budget``) and the ``sitl`` / ``fly`` commands (``cli``). See ``docs/link.md``."""
