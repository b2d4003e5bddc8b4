"""Protocol engine and the PMT fabrication protocol, installed as :mod:`pmt_lab.protocols`.

Protocols are UI-free: they never import textual, and they drive devices only
through the driver interfaces.
"""
