-- Named operator accounts, their browser sessions, and the audit log.
--
-- An operator signs in with a name and password (stored as an Argon2id PHC
-- string) and gets a session: a random secret in an HttpOnly cookie, stored
-- here as its SHA-256 like the API tokens. Roles: viewer (reads, e-stop),
-- operator (starts, stops, releases), admin (accounts, tokens, retention).
CREATE TABLE operators (
    id            INTEGER PRIMARY KEY,
    name          TEXT NOT NULL UNIQUE,
    role          TEXT NOT NULL CHECK (role IN ('viewer', 'operator', 'admin')),
    password_hash TEXT NOT NULL,
    created_at    REAL NOT NULL
);

CREATE TABLE sessions (
    hash        TEXT PRIMARY KEY,              -- SHA-256 of the cookie's secret, hex
    operator_id INTEGER NOT NULL REFERENCES operators(id) ON DELETE CASCADE,
    created_at  REAL NOT NULL,
    expires_at  REAL NOT NULL
) WITHOUT ROWID;
CREATE INDEX sessions_by_operator ON sessions(operator_id);

-- Every start, stop, e-stop and release, and every change of accounts and
-- tokens, with who did it. `actor` is an operator's name or `token <label>`.
CREATE TABLE audit (
    id        INTEGER PRIMARY KEY,
    at        REAL NOT NULL,
    actor     TEXT NOT NULL,
    role      TEXT NOT NULL,
    action    TEXT NOT NULL,
    robot_id  INTEGER,
    trial_id  INTEGER,
    detail    TEXT NOT NULL DEFAULT ''
);
CREATE INDEX audit_by_time ON audit(at);

-- A trial's record: free notes and tags, and the simulation batch it was
-- run in (the id of the batch's first trial; NULL for a robot trial).
ALTER TABLE trials ADD COLUMN notes TEXT NOT NULL DEFAULT '';
ALTER TABLE trials ADD COLUMN tags TEXT NOT NULL DEFAULT '[]';
ALTER TABLE trials ADD COLUMN batch INTEGER;
