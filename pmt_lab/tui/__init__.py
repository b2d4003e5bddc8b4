"""The Textual TUI for the bench: run the protocol, browse samples, designs and reports.

The app is built with its station passed in (through :class:`~pmt_lab.tui.context.
StationContext`), real or simulated; it never imports a simulator itself. Device I/O and
computation run in workers, results come back as messages, and the event loop never
blocks.
"""
