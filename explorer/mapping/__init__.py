"""Mapping: the growing log-odds occupancy grid the global layer plans on."""
