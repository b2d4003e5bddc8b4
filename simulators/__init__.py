"""Device simulators and film/scanner physics, installed as :mod:`pmt_lab.simulators`.

Simulators speak the device side of the same wire protocols the drivers use. Runtime
code (drivers, protocols, core) never imports this package; only the composition root
and the CLI's ``sim`` command do.
"""
