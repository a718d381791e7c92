"""Validated (outward-rounded interval) proofs about the leader's real, saturated, sampled loop:
the arithmetic (``interval``), the exact one-period map (``sampled_loop``), the invariance of a
level set of the bounded design's V (``invariance``), the reach from a start box (``reach``) and
the certificate file (``certificate``). numpy only; no solver decides anything here."""
