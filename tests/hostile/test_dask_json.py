"""Items 6-7 and the Dask notes: scheduler addresses, Dask missing, TLS flags, strict JSON."""

from __future__ import annotations

import json
import sys

import pytest

from acoustix.errors import AcoustixError


@pytest.mark.parametrize("address", ["garbage", "tcp://host:0", "tcp://h:99999", "tcp://a b:1", "http://x:80"])
def test_bad_scheduler_address_is_refused_up_front(address):
    from acoustix.experiments.executors import DaskExecutor

    with pytest.raises(AcoustixError, match="--scheduler"):
        DaskExecutor(scheduler=address)


def test_missing_dask_says_how_to_install(monkeypatch):
    from acoustix.experiments.executors import DaskExecutor

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    ex = DaskExecutor(workers=1)
    with pytest.raises(AcoustixError, match=r"pip install 'acoustix\[dask\]'"):
        list(ex.run("arrivals", "float64", 1, [object()], [None], key_prefix="k"))


def test_tls_flags_go_together(tmp_path):
    from acoustix.experiments.executors import DaskExecutor

    with pytest.raises(AcoustixError, match="go together"):
        DaskExecutor(workers=1, tls=(str(tmp_path / "ca.pem"), None, None))
    with pytest.raises(AcoustixError, match="no such file"):
        DaskExecutor(workers=1, tls=("a.pem", "b.pem", "c.pem"))
    with pytest.raises(AcoustixError, match="tls://"):
        DaskExecutor(scheduler="tls://127.0.0.1:8786")


def test_json_written_is_strict():
    import numpy as np

    from acoustix.experiments.io import dumps_strict

    text = dumps_strict({"a": float("nan"), "b": [float("inf"), 1.5], "c": np.float64("-inf"), "d": np.array([1.0, np.nan])})
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [None, 1.5], "c": None, "d": [1.0, None]}
