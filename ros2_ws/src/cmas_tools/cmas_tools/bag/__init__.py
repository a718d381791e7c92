"""Bags: the recorder node, the MCAP writer and reader, message definitions for schemas."""
