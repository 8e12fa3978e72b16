"""The only door to Mitsuba: point Dr.Jit at a usable libLLVM, import Mitsuba,
choose the variant.

``llvm_ad_rgb`` when a libLLVM >= 16 is found (see :mod:`harness.llvm`),
otherwise ``scalar_rgb`` with a note for the user; ``--variant`` overrides.
"""

from __future__ import annotations

from dataclasses import dataclass

from harness import llvm
from harness.errors import InputError

DEFAULT_JIT_VARIANT = "llvm_ad_rgb"
FALLBACK_VARIANT = "scalar_rgb"
SUPPORTED_VARIANTS = ("scalar_rgb", "llvm_ad_rgb", "cuda_ad_rgb")


@dataclass(frozen=True)
class VariantChoice:
    variant: str
    note: str = ""
    """One line for the user when the choice is not the default one."""


def choose_variant(requested: str | None = None) -> VariantChoice:
    libllvm = llvm.configure()
    if requested is not None:
        if requested not in SUPPORTED_VARIANTS:
            raise InputError(f"--variant: unknown variant {requested!r} (supported: {', '.join(SUPPORTED_VARIANTS)})")
        if requested.startswith("llvm") and libllvm is None:
            raise InputError(f"--variant {requested}: no libLLVM >= {llvm.MIN_VERSION} found "
                             f"(install {llvm.APT_PACKAGE}, or set DRJIT_LIBLLVM_PATH)")
        return VariantChoice(requested)
    if libllvm is None:
        return VariantChoice(FALLBACK_VARIANT,
                             f"no libLLVM >= {llvm.MIN_VERSION} found: Mitsuba runs the {FALLBACK_VARIANT} variant")
    return VariantChoice(DEFAULT_JIT_VARIANT)


def load_mitsuba(variant: str):
    """Import Mitsuba with ``variant`` active and return the module."""
    llvm.configure()
    import mitsuba as mi  # deferred: Dr.Jit must see DRJIT_LIBLLVM_PATH first

    if variant not in mi.variants():
        raise InputError(f"--variant: {variant!r} is not in this Mitsuba build ({', '.join(mi.variants())})")
    try:
        mi.set_variant(variant)
    except Exception as e:  # e.g. cuda_ad_rgb without a GPU
        raise InputError(f"--variant {variant}: cannot be used here: {e}") from None
    return mi


def mitsuba_version() -> str:
    import mitsuba as mi

    return mi.__version__
