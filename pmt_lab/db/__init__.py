"""The sample database: models, migrations, the file store and repository functions.

Never imports a user interface or a simulator. Engines are built only by
:func:`pmt_lab.db.open_database`, never at import time.
"""

from pmt_lab.db.database import Database, create_db_engine, redacted
from pmt_lab.db.migrate import open_database, upgrade

__all__ = ["Database", "create_db_engine", "open_database", "redacted", "upgrade"]
