"""The GDAE global layer: POIs, node memory, IDLE scoring, grid planning, nearest frontier, Algorithm 1."""
