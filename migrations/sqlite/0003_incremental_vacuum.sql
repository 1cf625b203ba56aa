-- no-transaction
-- Retention: deleted trials give their pages back to the file system
-- (`PRAGMA incremental_vacuum` after a delete, server/src/api/retention.rs).
-- auto_vacuum changes only with a VACUUM, which cannot run in a
-- transaction; on a large existing database this one VACUUM takes a while.
PRAGMA auto_vacuum = INCREMENTAL;
VACUUM;
