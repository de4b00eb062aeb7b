"""Hokuyo SCIP 2.0 scanners (URG-04LX, UTM-30LX): wire protocol codecs (the client builds on them)."""
