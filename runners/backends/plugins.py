"""Plugin references: a module of yours named by its module name or by its file.

A plugin is a module that registers backends (or objectives, figures, controllers) when
it is imported. It is named on the command line (``--plugins``), in the environment
(:data:`PLUGINS_ENV`) or in a study file's ``plugins``, each entry a module name or the
path of a ``.py`` file (or of a package folder). :func:`resolve` turns an entry into a
*reference* that means the same in every process: an absolute path, or a module name to
import from the Python path. The parent resolves; its spawned workers import the same
references (:func:`import_plugin`), whatever their ``sys.path``. Every failure is one
:class:`PluginError` line that names the plugin, the cause and the fix.

The source of a plugin's backend is not part of a run's identity (its ``version`` is);
:func:`source_hash` gives the hash that is recorded beside each of its runs, so that an
edit without a version bump is noticed (:mod:`runners.studies.plugin_source`).
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.machinery
import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

from idto_study.formulations.fields import ConfigError

__all__ = ["PLUGINS_ENV", "PluginError", "env_plugins", "import_plugin", "resolve",
           "resolve_all", "source_hash", "split"]

#: The environment variable that names plugins for every command (same syntax as --plugins).
PLUGINS_ENV = "IDTO_STUDY_PLUGINS"


class PluginError(ConfigError, ImportError):
    """A plugin that cannot be found or imported (one line: the plugin, the cause, the fix).

    A :class:`ConfigError` (the CLI exits 2 with the line) and an ``ImportError`` (what
    a failed entry point raised before, so callers that catch that keep working).
    """


def split(text: str | None) -> list[str]:
    """``"cma_backend.py, my_pkg.backends"`` -> ``["cma_backend.py", "my_pkg.backends"]``."""
    return [t.strip() for t in (text or "").split(",") if t.strip()]


def _is_path(entry: str) -> bool:
    """A file or folder (``x.py``, ``./pkg``, ``a/b.py``), not a dotted module name."""
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    return entry.endswith(".py") or any(s in entry for s in seps) or entry.startswith("~")


def resolve(entry: str, base: Path, origin: str) -> str:
    """The reference of one plugin entry: a path (relative to ``base``) made absolute; a
    module name that is a file or package in ``base`` made its absolute path (so that a
    module beside a study file is found without ``PYTHONPATH``); else the module name.

    Parameters
    ----------
    entry : str
        A module name (``my_backends``, ``pkg.mod``) or a path (``cma_backend.py``).
    base : Path
        The folder relative names are read in: a study file's, or the current one.
    origin : str
        Where the entry was given, for messages (``--plugins``, ``study.toml: study.plugins``).

    Raises
    ------
    PluginError
        A path that does not exist or is not a ``.py`` file or a package folder, or an
        entry that is neither a path nor a module name.
    """
    if _is_path(entry):
        path = (base / Path(entry).expanduser()).resolve()
        if not path.exists():
            raise PluginError(f"{origin}: plugin {entry!r}: no such file {path} -- fix: give the "
                              f"path of the plugin's .py file (relative paths are read in {base})")
        if path.is_dir() and not (path / "__init__.py").is_file():
            raise PluginError(f"{origin}: plugin {entry!r}: {path} is a folder without "
                              "__init__.py -- fix: name the .py file, or make the folder a package")
        if path.is_file() and path.suffix != ".py":
            raise PluginError(f"{origin}: plugin {entry!r}: {path} is not a .py file -- fix: "
                              "name the Python file that registers the backend")
        return str(path)
    parts = entry.split(".")
    if not all(p.isidentifier() for p in parts):
        raise PluginError(f"{origin}: plugin {entry!r}: neither a module name nor a .py file "
                          "-- fix: give e.g. my_backends (a module) or my_backends.py (a file)")
    head = base.joinpath(*parts)
    packages_beside = all((base.joinpath(*parts[:i]) / "__init__.py").is_file()
                          for i in range(1, len(parts)))
    if packages_beside:
        if head.with_suffix(".py").is_file():
            return str(head.with_suffix(".py").resolve())
        if (head / "__init__.py").is_file():
            return str(head.resolve())
    return entry


def resolve_all(entries: list[str] | tuple[str, ...], base: Path, origin: str) -> tuple[str, ...]:
    """:func:`resolve` of each entry, duplicates dropped (first kept)."""
    return tuple(dict.fromkeys(resolve(e, base, origin) for e in entries))


def env_plugins() -> tuple[str, ...]:
    """The references of :data:`PLUGINS_ENV` (relative names read in the current folder)."""
    return resolve_all(split(os.environ.get(PLUGINS_ENV)), Path.cwd(), PLUGINS_ENV)


def import_plugin(ref: str, origin: str = "plugin") -> str:
    """Import one plugin reference (again: nothing happens) and return its module name.

    Raises
    ------
    PluginError
        No such module, a module name taken by another file, or an exception raised
        while the plugin was imported (its type and first line).
    """
    if os.path.isabs(ref):
        return _import_file(Path(ref), origin)
    try:
        importlib.import_module(ref)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (ref == exc.name or ref.startswith(exc.name + ".")):
            raise PluginError(f"{origin}: plugin {ref!r}: no such module (no "
                              f"{ref.replace('.', '/')}.py where relative names are read, none "
                              "on the Python path) -- fix: give the path of its .py file, or "
                              "install its package") from None
        raise _failed(ref, origin, exc, f"python -c 'import {ref}'") from None
    except Exception as exc:  # whatever the plugin raised, said in one line
        raise _failed(ref, origin, exc, f"python -c 'import {ref}'") from None
    return ref


def _import_file(path: Path, origin: str) -> str:
    """Import a plugin file or package folder under its module name: its stem, prefixed by
    the packages (folders with ``__init__.py``) it sits in, as pytest names a test file.
    Each level is loaded from exactly its own file (never a same-named module found first
    on ``sys.path``); the top folder is appended to ``sys.path`` (last: it never shadows
    an installed module), so that the modules beside the plugin that it imports are found."""
    target = path.parent if path.name == "__init__.py" else path
    parts = [target.stem if target.is_file() else target.name]
    root = target.parent
    while (root / "__init__.py").is_file() and root.parent != root:
        parts.insert(0, root.name)
        root = root.parent
    name = ".".join(parts)
    if not all(p.isidentifier() for p in parts):
        raise PluginError(f"{origin}: plugin {str(path)!r}: {name!r} is not a module name -- fix: "
                          "rename the file to letters, digits and _ (e.g. cma_backend.py)")
    if str(root) not in sys.path:
        sys.path.append(str(root))
        _ROOTS.add(str(root))
    for i in range(1, len(parts) + 1):
        level = ".".join(parts[:i])
        where = target if i == len(parts) else root.joinpath(*parts[:i])  # a package above it
        module = sys.modules.get(level)
        # A top-level name an installed module has (cma.py beside the cma package) would
        # hide it from the plugin's own imports: refused, as a name already imported is.
        if module is not None:
            taken = getattr(module, "__file__", None) or "a built-in module"
        else:
            taken = _installed(level) if i == 1 else None
        if taken is not None and not _same_file(taken, where):
            raise PluginError(f"{origin}: plugin {str(path)!r}: the module name {level!r} is taken "
                              f"by {taken} -- fix: rename {where.name} (e.g. my_{where.name})")
        if module is None:
            try:
                _load(level, where)
            except Exception as exc:  # whatever the plugin raised, said in one line
                raise _failed(str(path), origin, exc, f"python {path}") from None
    return name


def _load(name: str, where: Path) -> ModuleType:
    """Module ``name`` executed from ``where`` (a ``.py`` file or a package folder), as the
    import system does: in ``sys.modules`` while it runs, removed if it raises."""
    package = where.is_dir()
    spec = importlib.util.spec_from_file_location(
        name, where / "__init__.py" if package else where,
        submodule_search_locations=[str(where)] if package else None)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    parent, _, child = name.rpartition(".")
    if parent:
        setattr(sys.modules[parent], child, module)
    return module


#: The folders :func:`_import_file` appended to ``sys.path`` (a plugin's, not an install).
_ROOTS: set[str] = set()


def _installed(name: str) -> str | None:
    """Where the Python path, plugin folders aside, has a top-level module ``name``."""
    if name in sys.builtin_module_names:
        return "a built-in module"
    spec = importlib.machinery.PathFinder.find_spec(name, [p for p in sys.path if p not in _ROOTS])
    return spec.origin if spec is not None and spec.origin else None


def _same_file(file: str, where: Path) -> bool:
    """Whether a module's ``file`` is ``where`` (a ``.py`` file, or a package folder's
    ``__init__.py``)."""
    try:
        own = Path(file)
        return (own.parent if where.is_dir() else own).resolve() == where.resolve()
    except (OSError, ValueError):
        return False


def _failed(plugin: str, origin: str, exc: BaseException, shows: str) -> PluginError:
    """The one line of a plugin whose import raised: its cause and the fix."""
    if isinstance(exc, SyntaxError):
        cause = f"SyntaxError: {exc.msg} ({Path(exc.filename or '?').name}, line {exc.lineno})"
    else:
        lines = str(exc).strip().splitlines()
        cause = type(exc).__name__ + (f": {lines[0]}" if lines else "")
    if isinstance(exc, ModuleNotFoundError) and exc.name:
        fix = (f"install the package that provides {exc.name!r} in this environment "
               f"({sys.executable} -m pip install ...)")
    else:
        fix = f"correct the plugin ({shows} shows the whole traceback)"
    return PluginError(f"{origin}: plugin {plugin!r}: importing it raised {cause} -- fix: {fix}")


@functools.cache
@functools.cache  # once per process: the source as it was when first asked, not re-read per run
def source_hash(cls: type) -> str | None:
    """16 hex digits of the SHA-256 of the file that defines ``cls``, as it was when first
    asked (at the start of a study run); None for a class of this package, whose code the
    commit and the ``version`` stand for, or when the file cannot be read."""
    module = cls.__module__
    if module == "idto_study" or module.startswith("idto_study."):
        return None
    file = getattr(sys.modules.get(module), "__file__", None)
    try:
        return hashlib.sha256(Path(file).read_bytes()).hexdigest()[:16] if file else None
    except OSError:
        return None
