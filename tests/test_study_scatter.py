"""scripts/study/scatter.py's difference of two ensembles (``--against``)."""

import math

import numpy as np
import pandas as pd

from scripts.study.scatter import difference


def _members(values: list[float]) -> pd.DataFrame:
    v = np.asarray(values)
    return pd.DataFrame({"q_over_p": v, "a": 2 * v, "an": v + 1.0, "at": -v})


def test_difference_adds_the_standard_errors_in_quadrature() -> None:
    a, b = _members([0.50, 0.52, 0.54, 0.56]), _members([0.40, 0.44, 0.48])
    d = difference(a, b).set_index("measure")
    se = math.hypot(np.std([0.50, 0.52, 0.54, 0.56], ddof=1) / 2, 0.04 / math.sqrt(3))
    assert math.isclose(d.loc["q_over_p", "difference"], 0.53 - 0.44)
    assert math.isclose(d.loc["q_over_p", "se"], se)
    assert math.isclose(d.loc["a", "difference"], 2 * (0.53 - 0.44))
    assert math.isclose(d.loc["at", "in_se"], -(0.53 - 0.44) / se)


def test_a_one_twin_reference_borrows_the_ensembles_scatter() -> None:
    a, b = _members([0.50, 0.54]), _members([0.40])
    d = difference(a, b).set_index("measure")
    sd = np.std([0.50, 0.54], ddof=1)
    assert math.isclose(d.loc["q_over_p", "se"], math.hypot(sd / math.sqrt(2), sd))
