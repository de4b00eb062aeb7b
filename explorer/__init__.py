"""The onboard intelligence: mapping, planning, the learned local policy and the mission loop.

It imports :mod:`p3dx_driver`, never the reverse.
"""
