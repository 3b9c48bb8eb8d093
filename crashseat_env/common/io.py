"""Writing files safely: the one place below every module that writes a file.

This module owns the output-path checks (raised early, as ``ValueError``
naming the path), the atomic writes (a temporary file in the same folder,
then a rename, so an interrupted command leaves the previous file or none)
and the replacement of one generated section of a Markdown document; and
the file and JSON digests the manifests, caches and score identities use.
It imports nothing of the package.
"""
from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path


def _probe_folder(folder: Path, name: str, for_what: str) -> None:
    """Create and remove a temporary file named like the output, to prove it can be written."""
    if not os.access(folder, os.W_OK):
        raise ValueError(f"output folder {str(folder)!r} is not writable (for {for_what!r})")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".tmp")
    except OSError as exc:
        raise ValueError(f"cannot write {for_what!r}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(tmp)


def output_target(path) -> tuple[Path, bool]:
    """Where a write to ``path`` lands and whether it is a stream: a symlink is followed to its target (which is
    then written atomically, the link kept); a character device or FIFO (``/dev/null``, a pipe) is a stream,
    written directly; any other special file is refused."""
    path = Path(path)
    try:
        if path.is_symlink():
            path = path.resolve()
        if path.exists() and not path.is_file() and not path.is_dir():
            mode = path.stat().st_mode
            if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
                return path, True
            raise ValueError(f"output path {str(path)!r} is a special file (neither a regular file, a character "
                             "device nor a FIFO); refusing to write it")
    except OSError as exc:
        raise ValueError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    return path, False


def check_output_path(path) -> Path:
    """Raise ``ValueError`` early unless ``path`` can be written: its folder exists and is writable (a symlink
    is checked at its target; a character device or FIFO needs only to be writable)."""
    path, stream = output_target(path)
    folder = path.parent if str(path.parent) else Path(".")
    if stream:
        if not os.access(path, os.W_OK):
            raise ValueError(f"output {str(path)!r} is not writable")
        return folder
    try:
        if not folder.is_dir():
            raise ValueError(f"output folder {str(folder)!r} does not exist (for {str(path)!r})")
        if path.is_dir():
            raise ValueError(f"output path {str(path)!r} is a folder, not a file")
    except OSError as exc:
        raise ValueError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    _probe_folder(folder, path.name, str(path))
    return folder


def check_output_folder(folder, option: str) -> Path:
    """Raise ``ValueError`` early unless ``folder`` exists and files can be written in it."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{option} folder {str(folder)!r} does not exist")
    _probe_folder(folder, "probe", str(folder))
    return folder


def check_creatable_folder(folder, option: str, for_file=None) -> Path:
    """Raise a one-line ``ValueError`` naming ``option`` and its path (``folder``, or the file ``for_file`` that
    goes in it) unless ``folder`` is a writable folder or can be created (its nearest existing ancestor is a
    writable folder); creates nothing.  The check a command makes before any work, ahead of
    :func:`make_output_folder`."""
    folder = Path(folder)
    subject = f"{option} {str(folder if for_file is None else for_file)!r}"
    try:
        if folder.exists():
            if not folder.is_dir():
                raise ValueError(f"{subject} is a file, not a folder" if for_file is None else
                                 f"{subject}: its folder {str(folder)!r} is a file")
            if not os.access(folder, os.W_OK | os.X_OK):
                raise ValueError(f"{subject}: the folder {str(folder)!r} is not writable")
            return folder
        ancestor = next((p for p in folder.parents if p.exists()), None)
        if ancestor is not None and not ancestor.is_dir():
            raise ValueError(f"{subject}: cannot create the folder, {str(ancestor)!r} is a file")
        if ancestor is not None and not os.access(ancestor, os.W_OK | os.X_OK):
            raise ValueError(f"{subject}: cannot create the folder, {str(ancestor)!r} is not writable")
    except OSError as exc:
        raise ValueError(f"{subject}: {exc.strerror or exc}") from None
    return folder


def make_output_folder(folder, option: str) -> Path:
    """Create ``folder`` and its missing parents (nothing when it exists) and prove a file can be written in it;
    a one-line ``ValueError`` naming ``option`` and ``folder`` when it is a file or cannot be created."""
    folder = check_creatable_folder(folder, option)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{option} {str(folder)!r}: cannot create the folder, {exc.strerror or exc}") from None
    try:
        _probe_folder(folder, "probe", str(folder))
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from None
    return folder


def check_output_file(path, option: str, create_folder: bool = False) -> Path:
    """:func:`check_output_path` for the file of ``option``, its messages naming the option.  With
    ``create_folder`` a missing folder of the file is not an error: it must be creatable
    (:func:`check_creatable_folder`), and is created by :func:`make_output_file_folder`."""
    if str(path).endswith(("/", os.sep)) or Path(path).name in ("", ".", ".."):
        raise ValueError(f"{option} {str(path)!r} names a folder, not a file")
    target, stream = output_target(path)
    folder = target.parent if str(target.parent) else Path(".")
    if create_folder and not stream and not folder.is_dir():
        return check_creatable_folder(folder, option, for_file=path)
    try:
        return check_output_path(path)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from None


def make_output_file_folder(path, option: str) -> Path:
    """Create the missing folders of the file ``path`` (see :func:`make_output_folder`) and check the file can
    be written there (:func:`check_output_file`)."""
    target, stream = output_target(path)
    if not stream:
        make_output_folder(target.parent if str(target.parent) else Path("."), option)
    return check_output_file(path, option)


PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def check_plot_path(path, option: str = "--plot") -> Path:
    folder = check_output_path(path)
    if Path(path).suffix.lower() not in PLOT_SUFFIXES:
        raise ValueError(f"{option} {str(path)!r} must end in one of {', '.join(PLOT_SUFFIXES)}")
    return folder


def atomic_write(path, write, suffix: str = ".tmp") -> None:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it over ``path``.

    A symlink's target is replaced (the link stays); a character device or FIFO is written directly.  An
    ``OSError`` on the way (a full disk, say) becomes a one-line ``ValueError`` naming the path, and the
    temporary file is removed."""
    folder = check_output_path(path)
    path, stream = output_target(path)
    if stream:
        try:
            write(str(path))
        except OSError as exc:
            raise ValueError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
        return
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise ValueError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
        raise


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename."""
    def write(tmp):
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            if os.path.isfile(tmp):
                os.fsync(fh.fileno())
    atomic_write(path, write)


def atomic_savefig(fig, path) -> None:
    """Save a matplotlib figure atomically (same rules as :func:`atomic_write_text`)."""
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110), suffix=Path(path).suffix or ".png")


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (same rules as :func:`atomic_write_text`)."""
    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(data)
    atomic_write(path, write)


def write_section(path, name: str, text: str, title: str = "# Generated report") -> None:
    """Replace the ``name`` section of a Markdown file (between marker comments), keeping the others."""
    path = Path(path)
    begin, end = f"<!-- begin:{name} -->", f"<!-- end:{name} -->"
    block = f"{begin}\n{text.rstrip()}\n{end}\n"
    old = path.read_text() if path.exists() else ""
    if "<!-- begin:" not in old:
        old = f"{title}\n\nEach section below is written by a command of the project; nothing here is typed by hand.\n"
    if begin in old and end in old:
        new = old[:old.index(begin)] + block + old[old.index(end) + len(end):].lstrip("\n")
    else:
        new = old.rstrip() + "\n\n" + block
    atomic_write_text(path, new)


def source_checkout() -> Path | None:
    """The repository root when the package runs from a source checkout of crashseat-env (imported from it, or
    run with the checkout as the working folder), else None (an installed package)."""
    for root in (Path(__file__).resolve().parents[2], Path.cwd()):
        project = root / "pyproject.toml"
        try:
            if (project.is_file() and (root / "docs").is_dir() and (root / "crashseat_env").is_dir()
                    and 'name = "crashseat-env"' in project.read_text()):
                return root
        except OSError:
            continue
    return None


def docs_folder(given=None, quick: bool = False) -> Path | None:
    """The folder a command that regenerates the project's documents writes into.

    ``given`` (a ``--docs`` option) is checked and used.  Otherwise a full run from a source checkout writes
    the checkout's ``docs/``; a quick (smoke) run, or a run from an installed package, writes nothing
    (None: the command prints its document instead), so that no command leaves files it was not asked for
    and smoke figures never overwrite the committed ones.
    """
    if given is not None:
        return check_output_folder(given, "--docs")
    if quick:
        return None
    root = source_checkout()
    return None if root is None else root / "docs"


def sha256_file(path) -> str:
    """SHA-256 of a file's bytes."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_json(data) -> str:
    """SHA-256 of ``data`` as canonical JSON (sorted keys, no spaces)."""
    import hashlib
    import json

    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":"), default=str).encode()).hexdigest()
