-- salctl results database, schema version 1.
--
-- Plain DDL that SQLite and PostgreSQL both accept. salctl creates the same schema from its
-- SQLAlchemy models (salctl/db/schema.py); tests/test_db.py proves the two agree, table by table.
--
-- Conventions:
--   * Timestamps are UTC ISO-8601 text with microseconds and offset, e.g.
--     2025-01-31T12:00:00.000000+00:00: fixed width, so text order is time order on every backend.
--   * Counters (env steps, gradient steps, samples updated) are cumulative at the end of the epoch
--     and BIGINT: at the paper's scale samples_updated passes 2^31.
--   * Tasks are a column (task_epochs.task), never part of a metric name.
--   * NULL in task_epochs.mean_return and epoch_stats.value stands for NaN, which SQLite cannot store.

CREATE TABLE schema_info (
    name TEXT NOT NULL,
    value TEXT NOT NULL,
    CONSTRAINT pk_schema_info PRIMARY KEY (name)
);

CREATE TABLE runs (
    run_id TEXT NOT NULL,
    status TEXT NOT NULL,
    config_json TEXT NOT NULL,
    config_hash TEXT NOT NULL,
    arch TEXT NOT NULL,
    alignment TEXT NOT NULL,
    alignment_ids_json TEXT NOT NULL,
    ratio TEXT NOT NULL,
    seed INTEGER NOT NULL,
    tasks_json TEXT NOT NULL,
    preset TEXT NOT NULL,
    epochs_planned INTEGER NOT NULL,
    run_dir TEXT NOT NULL,
    device TEXT NOT NULL,
    versions_json TEXT NOT NULL,
    worker TEXT,
    error TEXT,
    created_at TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT,
    heartbeat_at TEXT,
    CONSTRAINT pk_runs PRIMARY KEY (run_id),
    CONSTRAINT ck_runs_status CHECK (status IN ('pending', 'running', 'completed', 'failed'))
);

CREATE INDEX ix_runs_config_hash ON runs (config_hash);

CREATE TABLE epochs (
    run_id TEXT NOT NULL,
    epoch INTEGER NOT NULL,
    env_steps BIGINT NOT NULL,
    gradient_steps BIGINT NOT NULL,
    wall_time_s DOUBLE PRECISION NOT NULL,
    shares_json TEXT NOT NULL,
    created_at TEXT NOT NULL,
    CONSTRAINT pk_epochs PRIMARY KEY (run_id, epoch),
    CONSTRAINT fk_epochs_runs FOREIGN KEY (run_id) REFERENCES runs (run_id) ON DELETE CASCADE
);

CREATE TABLE task_epochs (
    run_id TEXT NOT NULL,
    epoch INTEGER NOT NULL,
    task TEXT NOT NULL,
    successes INTEGER NOT NULL,
    episodes INTEGER NOT NULL,
    success_rate DOUBLE PRECISION NOT NULL,
    mean_return DOUBLE PRECISION,
    env_steps BIGINT NOT NULL,
    samples_updated BIGINT NOT NULL,
    CONSTRAINT pk_task_epochs PRIMARY KEY (run_id, epoch, task),
    CONSTRAINT fk_task_epochs_epochs FOREIGN KEY (run_id, epoch)
        REFERENCES epochs (run_id, epoch) ON DELETE CASCADE
);

CREATE INDEX ix_task_epochs_task ON task_epochs (task);

CREATE TABLE epoch_stats (
    run_id TEXT NOT NULL,
    epoch INTEGER NOT NULL,
    name TEXT NOT NULL,
    value DOUBLE PRECISION,
    CONSTRAINT pk_epoch_stats PRIMARY KEY (run_id, epoch, name),
    CONSTRAINT fk_epoch_stats_epochs FOREIGN KEY (run_id, epoch)
        REFERENCES epochs (run_id, epoch) ON DELETE CASCADE
);

CREATE TABLE artifacts (
    run_id TEXT NOT NULL,
    kind TEXT NOT NULL,
    path TEXT NOT NULL,
    epoch INTEGER,
    meta_json TEXT NOT NULL,
    created_at TEXT NOT NULL,
    CONSTRAINT pk_artifacts PRIMARY KEY (run_id, kind, path),
    CONSTRAINT fk_artifacts_runs FOREIGN KEY (run_id) REFERENCES runs (run_id) ON DELETE CASCADE
);

INSERT INTO schema_info (name, value) VALUES ('application', 'salctl');
INSERT INTO schema_info (name, value) VALUES ('schema_version', '1');
