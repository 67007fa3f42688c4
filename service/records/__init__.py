"""Pick records: what each answered request was (its summary, its cloud, its images where the
policy keeps them), what the robot then did with its grasps (feedback), and the statistics of
both, in one SQL database (SQLite by default, any SQLAlchemy URL) migrated by Alembic."""
