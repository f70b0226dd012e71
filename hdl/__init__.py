"""Amaranth 0.5 components of siftrtl (DoG, OriMag, Kp, FIFOs, top level)."""
