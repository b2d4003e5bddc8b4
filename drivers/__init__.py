"""Device drivers, installed as :mod:`pmt_lab.drivers`.

Transports and one async driver class per device. Drivers never import a simulator
or a user interface; they only speak the device's wire protocol over a transport.
"""
