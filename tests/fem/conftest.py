import pytest

from fem_cases import astm_case, rectangle_case


@pytest.fixture
def astm():
    return astm_case()


@pytest.fixture
def rect():
    return rectangle_case()
