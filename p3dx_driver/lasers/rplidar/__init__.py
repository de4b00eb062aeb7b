"""Slamtec RPLIDAR: wire protocol codecs (the serial client builds on them)."""
