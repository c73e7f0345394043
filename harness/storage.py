"""Where the studies live: SQLite at `<env>.db` in the current folder by default, or a PostgreSQL URL for
workers on many machines; and the lock under which a worker decides whether to start a trial.

Every check here runs before anything is created, so bad input leaves what is stored as it was.
"""

from __future__ import annotations

import fcntl
import hashlib
import sqlite3
import tempfile
import time
import warnings
from contextlib import closing, contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

import optuna
import sqlalchemy
from optuna.artifacts import FileSystemArtifactStore
from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.storages._rdb.models import BaseModel as _OptunaTables

from rig.envs import file_stem

if TYPE_CHECKING:  # torch: imported by the workers that train, not by every command that opens a storage
    from rig.pretrain_cache import PretrainCache

SQLITE_TIMEOUT_S = 60
"""how long a SQLite writer waits for another one (the busy timeout); a storage write takes milliseconds"""
CREATE_ATTEMPTS = 5
"""tries at opening a storage whose schema another process is creating at the same moment"""
MAX_RETRIES = 3
"""a trial whose worker died is retried this often, then given up (and TPE samples a new one)"""
LOCK_TIMEOUT_S = 300
"""how long a worker waits for the claim lock, held for milliseconds, before it gives up with an error"""
WEIGHTS = "weights"
"""the artifact folder's subfolder of the finished trials' networks"""
PRETRAINED = "pretrained"
"""the artifact folder's subfolder of pretrained VAEs (rig.pretrain_cache)"""
CHECKPOINTS = "checkpoints"
"""the artifact folder's subfolder of running trials' checkpoints (rig.checkpoint)"""
TENSORBOARD = "tensorboard"
"""the artifact folder's subfolder of the trials' TensorBoard event files (rig.tensorboard_log)"""
ARTIFACTS_ATTR = "artifacts"
"""the study user attribute naming the artifact folder of its trials (absolute), for the reports"""
_SQLITE_HEADER = b"SQLite format 3\x00"
_OPTUNA_TABLES = frozenset(_OptunaTables.metadata.tables) | {"alembic_version"}
_LOCK_KEY = int.from_bytes(hashlib.sha256(b"rig-autotune claim").digest()[:8], "big", signed=True)

optuna.logging.set_verbosity(optuna.logging.WARNING)  # the progress lines and the workers' lines say it once
# Heartbeats, their retry callback and fail_stale_trials are experimental in Optuna; relied on knowingly.
warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


@sqlalchemy.event.listens_for(sqlalchemy.engine.Engine, "connect")
def _sqlite_wal(dbapi_connection, _record) -> None:
    # WAL: readers (the dashboard, the reports) never block a writer and a writer never blocks them.
    if isinstance(dbapi_connection, sqlite3.Connection):
        dbapi_connection.execute("PRAGMA journal_mode=WAL")


@dataclass(frozen=True)
class StorageTarget:
    """A validated storage and the artifact folder that goes with it."""

    url: str
    """SQLAlchemy URL"""
    sqlite_path: Path | None
    """the database file when the URL is SQLite, else None"""
    artifacts: Path
    """folder of the FileSystemArtifactStore that holds the trials' evaluation trajectories"""

    @property
    def shown(self) -> str:
        """The URL with any password hidden, for messages."""
        return shown_url(self.url)

    def open(self, heartbeat_s: int | None = None, grace_period_s: int | None = None) -> RDBStorage:
        """The Optuna storage; with a heartbeat for a worker, whose dead trials are then failed and retried."""
        if self.sqlite_path is not None:
            engine_kwargs = {"connect_args": {"timeout": SQLITE_TIMEOUT_S}}
        else:
            engine_kwargs = {"pool_pre_ping": True}  # a server restart costs a reconnect, not a worker
        heartbeat = {}
        if heartbeat_s is not None:
            heartbeat = dict(heartbeat_interval=heartbeat_s, grace_period=grace_period_s,
                             heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRIES))
        # SQLite: processes opening a new DB at once (workers, a dashboard, a report) take turns, since
        # concurrent schema creation fails in several ways; PostgreSQL's losers retry in _open.
        turn = self.lock().held() if self.sqlite_path is not None else nullcontext()
        try:
            with turn:
                return self._open(engine_kwargs, heartbeat)
        except OSError:  # a read-only folder takes no lock file, and nobody creates a schema there
            return self._open(engine_kwargs, heartbeat)

    def _open(self, engine_kwargs: dict, heartbeat: dict) -> RDBStorage:
        for attempt in range(CREATE_ATTEMPTS):
            try:
                return RDBStorage(self.url, engine_kwargs=engine_kwargs, **heartbeat)
            except (sqlalchemy.exc.OperationalError, sqlalchemy.exc.IntegrityError) as error:
                # Processes creating a new DB's schema at once (workers, a dashboard, a report): the
                # losers' CREATE TABLE or version row fails, and soon the schema they wanted exists.
                message = str(error).lower()  # SQLite: "UNIQUE constraint failed"; PostgreSQL: "... unique ..."
                if attempt + 1 < CREATE_ATTEMPTS and ("already exists" in message or "unique" in message):
                    time.sleep(0.2 * (attempt + 1))
                    continue
                raise ValueError(f"cannot open storage {self.shown}: {_first_line(error)}") from None
            except Exception as error:  # e.g. a schema written by another Optuna version
                raise ValueError(f"cannot open storage {self.shown}: {_first_line(error)}") from None

    def artifact_store(self) -> FileSystemArtifactStore:
        self.artifacts.mkdir(parents=True, exist_ok=True)
        return FileSystemArtifactStore(str(self.artifacts))

    @property
    def checkpoints(self) -> Path:
        """Folder of the running trials' checkpoints, `<study>/trial-<number>.pt`: inside the artifact
        folder, so that workers on other machines that share it resume each other's trials."""
        return self.artifacts / CHECKPOINTS

    @property
    def weights(self) -> Path:
        """Folder of the finished trials' networks, `<study>/trial-<number>.pt` (rig.checkpoint.RunWeights): the
        best trials' (Keep.all_weights: every COMPLETE trial's), what a replay of a trial's policy loads."""
        return self.artifacts / WEIGHTS

    def trial_weights(self, study: str, number: int) -> Path:
        """The networks of trial `number` of `study`, in `weights`."""
        return self.weights / study / f"trial-{number}.pt"

    @property
    def tensorboard(self) -> Path:
        """Folder of the trials' TensorBoard event files, `<study>/trial-<number>/`: `tensorboard --logdir` on it
        shows every trial of every study of the storage, named by both."""
        return self.artifacts / TENSORBOARD

    def trial_tensorboard(self, study: str, number: int) -> Path:
        """The event files' folder of trial `number` of `study`, in `tensorboard`."""
        return self.tensorboard / study / f"trial-{number}"

    def pretrain_cache(self) -> PretrainCache:
        """Pretrained VAEs shared by the study's trials, beside their artifacts (derived data: safe to delete)."""
        from rig.pretrain_cache import PretrainCache

        return PretrainCache(self.artifacts / PRETRAINED)

    def check_artifacts(self) -> None:
        check_writable(self.artifacts, "the artifact folder")

    def record_artifacts(self, study: optuna.Study) -> None:
        """Stores the artifact folder with the study, so that a report finds it from the study alone."""
        folder = str(self.artifacts.resolve())
        if study.user_attrs.get(ARTIFACTS_ATTR) != folder:
            study.set_user_attr(ARTIFACTS_ATTR, folder)

    def lock(self) -> ClaimLock:
        return ClaimLock(self)


class ClaimLock:
    """Serialises the workers' "count the trials, then start one" step, so that the budget is never
    exceeded; held for milliseconds. SQLite (one machine): an flock on `<db>-lock` (never on the
    database file itself: closing any descriptor of it drops SQLite's own POSIX locks).
    PostgreSQL (many machines): a session advisory lock, released by the server if the worker dies."""

    def __init__(self, target: StorageTarget):
        self._path = None if target.sqlite_path is None else Path(f"{target.sqlite_path}-lock")
        self._engine = None if self._path else sqlalchemy.create_engine(target.url, pool_size=1, pool_pre_ping=True)

    @contextmanager
    def held(self) -> Iterator[None]:
        """ValueError with one line after LOCK_TIMEOUT_S: a holder that hangs (a stopped process, a lost
        connection the server has not noticed) must not stall every worker silently."""
        if self._path is not None:
            with self._path.open("a") as handle:
                deadline = time.monotonic() + LOCK_TIMEOUT_S
                while True:
                    try:
                        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                        break
                    except BlockingIOError:
                        if time.monotonic() > deadline:
                            raise ValueError(f"{self._path} held by another process for over {LOCK_TIMEOUT_S} s") \
                                from None
                        time.sleep(0.05)
                yield
            return
        with self._engine.connect() as connection:
            # lock_timeout bounds the wait for any lock, advisory ones included.
            connection.execute(sqlalchemy.text(f"SET lock_timeout = '{LOCK_TIMEOUT_S}s'"))
            try:
                connection.execute(sqlalchemy.text("SELECT pg_advisory_lock(:key)"), {"key": _LOCK_KEY})
            except sqlalchemy.exc.OperationalError as error:
                raise ValueError(f"the claim lock: {_first_line(getattr(error, 'orig', error))}") from None
            try:
                yield
            finally:
                connection.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:key)"), {"key": _LOCK_KEY})


@dataclass(frozen=True)
class Keep:
    """What the workers keep in the artifact folder once a trial has ended."""

    checkpoints: bool = False
    """every trial's checkpoint (its whole state, mostly the buffer's frames); else deleted once the trial has ended
    for good"""
    all_weights: bool = False
    """every COMPLETE trial's weights; else only those of the study's best trials (best_trials: the best, or a
    multi-objective study's Pareto front)"""


def resolve(env: str | None, db: str | None, url: str | None, artifacts: str | None,
            must_exist: bool) -> StorageTarget:
    """The storage named by --db or --storage (default `default_db(env)`), validated; ValueError with one
    clear line otherwise. `must_exist`: the storage must already hold studies (worker, confirm, dashboard)."""
    if db and url:
        raise ValueError("give --db or --storage, not both")
    if url:
        try:
            parsed = sqlalchemy.engine.make_url(url)
        except sqlalchemy.exc.ArgumentError:
            raise ValueError(f"--storage {url!r} is not a SQLAlchemy URL (e.g. postgresql://user:pw@host/db)") from None
        if parsed.get_backend_name() == "sqlite":
            if not parsed.database or parsed.database == ":memory:":
                raise ValueError("--storage: a SQLite URL needs a file (sqlite:///path/to.db)")
            db = parsed.database
        elif parsed.get_backend_name() == "postgresql":
            _check_connects(parsed)
            return StorageTarget(url=url, sqlite_path=None,
                                 artifacts=Path(artifacts) if artifacts else Path("artifacts").resolve())
        else:
            raise ValueError(f"--storage: {parsed.get_backend_name()} is not supported; use SQLite or PostgreSQL")
    if db is None:
        if env is None:
            raise ValueError("give --db or --storage")
        db = default_db(env)
    path = Path(db).resolve()
    _check_sqlite(path, must_exist)
    return StorageTarget(url=f"sqlite:///{path}", sqlite_path=path,
                         artifacts=Path(artifacts) if artifacts else Path(f"{path}-artifacts"))


def default_db(name: str) -> Path:
    """`<name>.db` in the current folder (a user's `module:ns/Id` as rig.envs.file_stem writes it): the default
    storage of env `name`'s studies (and of E1's), as results/<profile>/ holds them, never inside the installed
    package. Not in a folder of its own: one named like a package (studies/) would hide that package from
    `python -m` there, in an editable install."""
    return Path(f"{file_stem(name)}.db")


def local_dbs() -> list[Path]:
    """The SQLite files in the current folder (`*.db`), sorted: what a report given no storage reads."""
    return sorted(p for p in Path().glob("*.db") if p.is_file())


def latest_db() -> Path:
    """Of local_dbs(), the one written last (a running study writes its -wal file): the latest study's,
    for a dashboard given no storage."""
    found = local_dbs()
    if not found:
        raise ValueError(f"no database (*.db) in {str(Path.cwd())!r}; run `rig-autotune study` first, or give "
                         "--env, --db or --storage")
    return max(found, key=lambda p: max(f.stat().st_mtime for f in (p, Path(f"{p}-wal")) if f.exists()))


def _check_sqlite(path: Path, must_exist: bool) -> None:
    if path.is_dir():
        raise ValueError(f"database {str(path)!r} is a directory, not a file")
    if not path.exists():
        if must_exist:
            raise ValueError(f"database {str(path)!r} does not exist; run `rig-autotune study` first")
        if not path.parent.is_dir():
            raise ValueError(f"cannot create database {str(path)!r}: folder {str(path.parent)!r} does not exist")
        return
    try:
        with path.open("rb") as handle:
            header = handle.read(len(_SQLITE_HEADER))
    except OSError as error:
        raise ValueError(f"cannot read database {str(path)!r}: {error.strerror}") from None
    if header != _SQLITE_HEADER:
        if header or must_exist:
            raise ValueError(f"{str(path)!r} is not a SQLite database")
        return  # an empty file: SQLite makes it a database
    tables = _tables(path)
    # Some of Optuna's tables and nothing else: another process is writing the schema of a new DB right now.
    if not (tables <= _OPTUNA_TABLES or {"studies", "trials", "alembic_version"} <= tables):
        raise ValueError(f"{str(path)!r} is a SQLite database but not an Optuna storage")


def _tables(path: Path, attempts: int = 3) -> set[str]:
    """The tables of a SQLite file. A failed read is tried again a second later: once, right after a
    4-worker study ended, a DB that reads cleanly read as "malformed" (its last writers were closing it);
    a DB that is really damaged fails every time."""
    for attempt in range(attempts):
        try:
            with closing(sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True, timeout=SQLITE_TIMEOUT_S)) as connection:
                return {row[0] for row in connection.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        except sqlite3.Error as error:
            if attempt == attempts - 1:
                raise ValueError(f"cannot read database {str(path)!r}: {error}") from None
            time.sleep(1.0)


def _check_connects(url: sqlalchemy.engine.URL) -> None:
    shown = url.render_as_string(hide_password=True)
    try:
        engine = sqlalchemy.create_engine(url, connect_args={"connect_timeout": 10}, poolclass=sqlalchemy.pool.NullPool)
        with engine.connect():
            pass
    except ModuleNotFoundError as error:
        raise ValueError(f"cannot use storage {shown}: {error} (pip install 'psycopg[binary]')") from None
    except sqlalchemy.exc.SQLAlchemyError as error:
        raise ValueError(f"cannot connect to storage {shown}: {_first_line(getattr(error, 'orig', error))}") from None


def _first_line(error: BaseException) -> str:
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[0] if lines else type(error).__name__


def shown_url(url: str) -> str:
    """`url` with any password hidden, for messages."""
    try:
        return sqlalchemy.engine.make_url(url).render_as_string(hide_password=True)
    except sqlalchemy.exc.ArgumentError:
        return "the storage URL given"


def check_writable(folder: Path, what: str) -> None:
    """ValueError with one line unless `folder` can be written, or created; creates nothing."""
    existing = Path(folder)
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"cannot write {what} {str(folder)!r}: {str(existing)!r} is not a folder")
    try:
        with tempfile.TemporaryFile(dir=existing):  # a probe: a read-only or full disk fails here, root or not
            pass
    except OSError as error:
        raise ValueError(f"cannot write {what} {str(folder)!r}: {str(existing)!r}: {error.strerror or error}") from None


def trials_with_heartbeat(storage: RDBStorage, trial_ids: list[int]) -> set[int]:
    """Those of the trials that have a heartbeat row (Optuna's schema; its API says only which are stale)."""
    if not trial_ids:
        return set()
    query = sqlalchemy.text("SELECT trial_id FROM trial_heartbeats WHERE trial_id IN :ids").bindparams(
        sqlalchemy.bindparam("ids", expanding=True))
    with storage.engine.connect() as connection:
        return {row[0] for row in connection.execute(query, {"ids": trial_ids})}


def load_study(storage: RDBStorage, name: str, sampler: optuna.samplers.BaseSampler | None = None,
               pruner: optuna.pruners.BasePruner | None = None) -> optuna.Study:
    """An existing study; ValueError naming the studies there are otherwise. No pruner unless given: only a
    worker prunes, with its plan's (StudyPlan.optuna_pruner)."""
    names = optuna.get_all_study_names(storage)
    if name not in names:
        raise ValueError(f"no study {name!r} in this storage; it holds: {', '.join(names) or 'none'}")
    return optuna.load_study(study_name=name, storage=storage, sampler=sampler,
                             pruner=pruner or optuna.pruners.NopPruner())


def kept_weights(target: StorageTarget, name: str, number: int | None = None) -> tuple[int, Path]:
    """The number and the weights file (rig.checkpoint.RunWeights) of trial `number` of study `name`, by default its
    best; ValueError with one line where the study, the trial or its file is not there."""
    study = load_study(target.open(), name)
    if number is None:
        if len(study.directions) > 1:
            raise ValueError(f"{name} is multi-objective, with no one best trial: give --trial N, a trial of its "
                             "Pareto front")
        try:
            number = study.best_trial.number
        except ValueError:
            raise ValueError(f"{name} has no COMPLETE trial yet") from None
    if not any(t.number == number for t in study.get_trials(deepcopy=False)):
        raise ValueError(f"{name} has no trial {number}")
    path = target.trial_weights(name, number)
    if not path.exists():
        raise ValueError(f"trial {number} of {name} kept no weights in {str(path.parent)!r}: a study keeps its best "
                         "trials' (`--keep-weights all` keeps every COMPLETE trial's)")
    return number, path
