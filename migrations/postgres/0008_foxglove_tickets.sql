-- Single-use tickets for the Foxglove socket (/api/v1/foxglove): the
-- ticket's SHA-256, who minted it with which credential (its stored hash),
-- and when it stops being accepted [UNIX s].
CREATE TABLE foxglove_tickets (
    hash TEXT PRIMARY KEY,
    actor TEXT NOT NULL,
    role TEXT NOT NULL,
    credential_kind TEXT NOT NULL,
    credential_hash TEXT NOT NULL,
    expires_at DOUBLE PRECISION NOT NULL
);
