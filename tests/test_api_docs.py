"""Every public callable of jaxssl has a docstring that ``help()`` shows.

Public = listed in the ``__all__`` of a jaxssl package (``jaxssl``, ``jaxssl.doa``, ...), plus
the public methods of the classes listed there.
"""

import importlib
import inspect
import pkgutil
import re

import pytest

import jaxssl

PACKAGES = ["jaxssl"] + sorted(m.name for m in pkgutil.walk_packages(jaxssl.__path__, "jaxssl.")
                               if m.ispkg)


def _own_doc(obj) -> str:
    """The object's own docstring (not inherited, not NamedTuple's generated ``Name(a, b)``)."""
    doc = (getattr(obj, "__doc__", None) or "").strip()
    if isinstance(obj, type) and re.fullmatch(rf"{re.escape(obj.__name__)}\(.*\)", doc, re.S):
        return ""
    return doc


def _public_callables(pkg_name):
    pkg = importlib.import_module(pkg_name)
    for name in getattr(pkg, "__all__", []):
        obj = getattr(pkg, name)
        if inspect.ismodule(obj) or not callable(obj):
            continue
        yield f"{pkg_name}.{name}", obj
        if isinstance(obj, type) and obj.__module__.startswith("jaxssl"):
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(member, (staticmethod, classmethod)):
                    member = member.__func__
                if inspect.isfunction(member):
                    yield f"{pkg_name}.{name}.{attr}", member


def test_packages_found():
    assert {"jaxssl.doa", "jaxssl.signal", "jaxssl.learn", "jaxssl.eval"} <= set(PACKAGES)


@pytest.mark.parametrize("pkg_name", PACKAGES)
def test_every_public_callable_has_a_docstring(pkg_name):
    pkg = importlib.import_module(pkg_name)
    assert _own_doc(pkg), f"{pkg_name}: the package has no docstring"
    items = list(_public_callables(pkg_name))
    missing = [qual for qual, obj in items if not _own_doc(obj)]
    assert not missing, f"public callables without a docstring: {missing}"


def test_help_shows_the_doa_kernels_arguments():
    """The MUSIC / SRP docstrings are literal (help() shows them) and name the static args."""
    from jaxssl import doa

    for fn in (doa.music, doa.norm_music, doa.srp_phat):
        text = pydoc_text(fn)
        for word in ("Args:", "Returns:", "References:", "nfft", "Static", "[n_az]"):
            assert word in text, f"help({fn.__name__}) lacks {word!r}"


def pydoc_text(obj) -> str:
    import pydoc

    return pydoc.render_doc(obj, renderer=pydoc.plaintext)
