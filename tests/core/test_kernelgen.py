"""The generated unrolled kernels (core/match/_unrolled_eval.py) match their generator and the bone table."""

from pathlib import Path

from sketchanim.core import match
from sketchanim.core.match import _kernel_ops, _kernelgen, _unrolled_eval, kernels


def test_generated_file_is_up_to_date():
    # a change to the bone table or the scratch layout needs `python -m sketchanim.core.match._kernelgen`
    assert _kernelgen.TARGET.read_text() == _kernelgen.source()
    assert _kernelgen.main(["--check"]) == 0


def test_generated_constants_match_the_tables():
    assert (_unrolled_eval.N_CENTRE, _unrolled_eval.N_LIMB) == (match.N_CENTRE, match.N_LIMB)
    assert _unrolled_eval.LANES == match.LANES == _kernel_ops.LANES
    assert int(_unrolled_eval.O_ERR) == _kernel_ops._R_ERR * _kernel_ops.LANES
    assert int(_unrolled_eval.O_EL) == _kernel_ops._R_EL * _kernel_ops.LANES
    for name in _kernelgen.OFFSETS:  # the offsets the kernels of kernels.py use too
        assert getattr(_unrolled_eval, name) == getattr(_kernel_ops, name), name


def test_check_reports_a_stale_file(tmp_path, monkeypatch, capsys):
    stale = tmp_path / "_unrolled_eval.py"
    stale.write_text("# old\n")
    monkeypatch.setattr(_kernelgen, "TARGET", stale)
    assert _kernelgen.main(["--check"]) == 1
    assert "STALE" in capsys.readouterr().out


def test_kernels_record_the_digest_of_the_files_they_compile_in():
    # numba's cache of the kernels is stamped with kernels.py alone: a change to these files
    # must come with a new KERNEL_SOURCES_SHA256 line, or stale kernels are loaded
    assert kernels.KERNEL_SOURCES_SHA256 == _kernelgen.kernel_sources_digest(), (
        "core/match/_kernel_ops.py, core/match/_unrolled_eval.py or core/bone_table.py changed: set "
        f"KERNEL_SOURCES_SHA256 in core/match/kernels.py to {_kernelgen.kernel_sources_digest()!r}")
    assert match.KERNEL_SOURCES_SHA256 == kernels.KERNEL_SOURCES_SHA256


def test_every_numba_function_of_the_package_is_in_kernels_py_or_a_digested_file():
    # a kernel in another module of the package would be cached with that module's stamp alone
    from numba.core.dispatcher import Dispatcher

    from sketchanim.core.match import codes, reference, staged_search, types

    digested = {(_kernelgen.TARGET.parent / n).resolve() for n in _kernelgen.KERNEL_SOURCES}
    assert Path(kernels.__file__).resolve() not in digested
    seen = 0
    for mod in (match, codes, reference, staged_search, types):
        for name, value in vars(mod).items():
            if isinstance(value, Dispatcher):
                seen += 1
                home = Path(value.py_func.__code__.co_filename).resolve()
                assert home == Path(kernels.__file__).resolve() or home in digested, (mod.__name__, name)
    assert seen >= 4  # _refine_kernel, gather_blocks, _code_kernel, _code


def test_generated_file_is_marked_generated():
    attrs = (Path(__file__).resolve().parents[2] / ".gitattributes").read_text().split("\n")
    assert "core/match/_unrolled_eval.py linguist-generated" in attrs


def test_prefetch_is_a_hint_that_changes_nothing_and_checks_its_index():
    import numpy as np
    import pytest
    from numba import njit
    from numba.core.errors import TypingError

    @njit
    def total_with_prefetch(a):
        s = 0.0
        for i in range(a.shape[0]):
            _kernel_ops.prefetch_l2(a, (i + 4096, 0))  # past the end: a hint, never a read
            s += a[i, 0] + a[i, 1]
        return s

    a = np.arange(20.0).reshape(10, 2)
    assert total_with_prefetch(a) == a.sum()

    @njit
    def wrong_arity(a):
        _kernel_ops.prefetch_l2(a, (0,))

    with pytest.raises(TypingError):
        wrong_arity(a)

