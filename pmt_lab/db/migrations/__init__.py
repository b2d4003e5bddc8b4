"""Alembic migrations of the sample database; run through :mod:`pmt_lab.db.migrate`."""
