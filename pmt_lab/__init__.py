"""pmt-lab: station software for Polymer Membrane Tensegrity fabrication.

The core (design, morph, evaluation, database, reports) never imports a face (TUI, CLI)
or a simulator; only the composition root (:mod:`pmt_lab.station`) chooses real or
simulated devices.
"""

__version__ = "0.1.0"
