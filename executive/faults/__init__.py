"""Fault injection: a catalogue of faults, their injection, and campaigns over them."""
