"""Reports computed from database rows (Table 1, Table 2); nothing here is stored twice."""
