"""The optional compiled part (pyproject.toml has the rest): OMPL's state validity checks through the exact
filter's kernel (binpick_core/collision/compiled_check.py). Built against nanobind 2.10 with the old libstdc++
string ABI so that it shares the ompl wheel's nanobind internals; if it cannot be built, binpick installs without
it and plans with the Python checker (same results, slower)."""

from setuptools import Extension, setup


def _extensions():
    try:
        import nanobind
    except ImportError:  # (a build without the build requirements: no extension)
        return []
    from pathlib import Path
    src = Path(nanobind.source_dir())
    return [Extension(
        "binpick_core.collision._ompl_state_check",
        sources=["binpick_core/collision/_ompl_state_check.cpp", str(src / "nb_combined.cpp")],
        include_dirs=[nanobind.include_dir(), str(src.parent / "ext" / "robin_map" / "include")],
        extra_compile_args=["-std=c++17", "-O2", "-fvisibility=hidden", "-fno-strict-aliasing",
                            "-D_GLIBCXX_USE_CXX11_ABI=0", "-DNDEBUG", "-DNB_COMPACT_ASSERTIONS"],
        extra_link_args=["-ldl"],
        language="c++",
        optional=True,  # no compiler: the Python checker, with one warning line when planning
    )]


setup(ext_modules=_extensions())
