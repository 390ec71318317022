"""Build and import the project MAVLink 2 dialect (``links/negotiation/dmpc.xml``).

The Python module is generated with pymavlink's mavgen into
``links/negotiation/_generated/dmpc.py`` (git-ignored) the first time it is needed, and
again whenever ``dmpc.xml`` is newer than the generated file. ``dmpc.xml``
includes ``common.xml``; the XML files shipped with pymavlink under
``pymavlink/dialects/v20/`` are copied next to it in a temporary build
directory, so generation works offline. The finished module is moved into
place with an atomic rename, so parallel processes (campaign workers) that
generate at the same time never import a half-written file.

If the package directory is read-only (a non-editable install), the module is
generated into a per-user directory under the system temp directory instead.

The imported module is cached in ``sys.modules`` under
``links.negotiation._generated.dmpc`` (the one module-level cache this package allows).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType

from links.errors import LinkError

DIALECT_XML = Path(__file__).with_name("dmpc.xml")
GENERATED_DIR = Path(__file__).with_name("_generated")
GENERATED_MODULE = GENERATED_DIR / "dmpc.py"
MODULE_NAME = "links.negotiation._generated.dmpc"


def _pymavlink_dialect_dir() -> Path:
    import pymavlink

    return Path(pymavlink.__file__).parent / "dialects" / "v20"


def needs_generation(xml_path: Path = DIALECT_XML, module_path: Path = GENERATED_MODULE) -> bool:
    """Whether the generated module is missing or older than the dialect XML.

    Parameters
    ----------
    xml_path, module_path
        The dialect XML and the generated Python module.

    Returns
    -------
    bool
        True when ``module_path`` must be (re)generated.
    """
    if not module_path.exists():
        return True
    return xml_path.stat().st_mtime > module_path.stat().st_mtime


def generate(xml_path: Path = DIALECT_XML, module_path: Path = GENERATED_MODULE) -> Path:
    """Generate the Python3 / MAVLink 2.0 module for ``xml_path`` with mavgen.

    Parameters
    ----------
    xml_path
        The project dialect XML (it may include pymavlink's ``common.xml``).
    module_path
        Where the generated module goes; written atomically.

    Returns
    -------
    pathlib.Path
        ``module_path``.

    Raises
    ------
    links.errors.LinkError
        If mavgen fails (its output is part of the message).
    """
    from pymavlink.generator import mavgen

    module_path.parent.mkdir(parents=True, exist_ok=True)
    init_file = module_path.parent / "__init__.py"
    if not init_file.exists():
        init_file.write_text('"""Generated code (git-ignored); see links/dialect.py."""\n')
    with tempfile.TemporaryDirectory(prefix="dmpc_mavgen_", dir=module_path.parent) as build:
        build_dir = Path(build)
        for included in _pymavlink_dialect_dir().glob("*.xml"):
            shutil.copy2(included, build_dir / included.name)
        build_xml = build_dir / xml_path.name
        shutil.copy2(xml_path, build_xml)
        out_py = build_dir / module_path.name
        opts = mavgen.Opts(
            str(out_py),
            wire_protocol=mavgen.mavparse.PROTOCOL_2_0,
            language="Python3",
            validate=False,
        )
        log = io.StringIO()
        try:
            with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                ok = mavgen.mavgen(opts, [str(build_xml)])
        except Exception as exc:  # mavgen raises assorted types; report them as one
            raise LinkError(f"mavgen failed for {xml_path}: {exc}\n{log.getvalue()}") from exc
        if ok is False or not out_py.exists():
            raise LinkError(f"mavgen produced no module for {xml_path}:\n{log.getvalue()}")
        os.replace(out_py, module_path)
    return module_path


def load_dialect() -> ModuleType:
    """Import the generated dialect module, generating it first if needed.

    Returns
    -------
    types.ModuleType
        The mavgen module (``MAVLink``, ``MAVLink_dmpc_trajectory_fragment_message``, ...).
    """
    cached = sys.modules.get(MODULE_NAME)
    if cached is not None:
        return cached
    module_path = GENERATED_MODULE
    if needs_generation(DIALECT_XML, module_path):
        try:
            generate(DIALECT_XML, module_path)
        except OSError:
            # read-only install (not editable): generate into a per-user temp directory
            module_path = Path(tempfile.gettempdir()) / f"dock_cosim_dmpc_{os.getuid()}" / "dmpc.py"
            if needs_generation(DIALECT_XML, module_path):
                generate(DIALECT_XML, module_path)
    spec = importlib.util.spec_from_file_location(MODULE_NAME, module_path)
    if spec is None or spec.loader is None:
        raise LinkError(f"cannot import generated dialect {module_path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[MODULE_NAME] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[MODULE_NAME]
        raise LinkError(f"generated dialect {module_path} does not import: {exc}") from exc
    return module


if __name__ == "__main__":
    print(generate())
