-- Methods and their submissions, as the server first stored them (IF NOT EXISTS: a
-- database made before migrations were versioned takes this step as already done).
CREATE TABLE IF NOT EXISTS methods (
    id BIGSERIAL PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    description TEXT NOT NULL,
    created BIGINT NOT NULL
);
CREATE TABLE IF NOT EXISTS submissions (
    id BIGSERIAL PRIMARY KEY,
    method_id BIGINT NOT NULL REFERENCES methods(id),
    sha256 TEXT NOT NULL,
    lines BIGINT NOT NULL,
    predictions TEXT NOT NULL,
    status TEXT NOT NULL,
    results TEXT,
    error TEXT,
    created BIGINT NOT NULL,
    UNIQUE (method_id, sha256)
);
