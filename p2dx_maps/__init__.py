"""Maps of the robot's world, shared by the emulator and the runtime.

``world`` holds the 2-D geometry (line segments, boxes), ``map_format`` reads and writes ARIA /
Mapper3 ``.map`` files, ``worlds`` names the built-in worlds, ``world_gen`` makes seeded random
offices and ``route`` plans the shortest route with a clearance. Units are millimetres and
degrees, as in the .map format. This package imports nothing else of the project.
"""
