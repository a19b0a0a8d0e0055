import pytest

from config import CONFIG_DIR, load_crane


@pytest.fixture(scope="session")
def crane():
    return load_crane()


@pytest.fixture(scope="session")
def geometry(crane):
    return crane.geometry


@pytest.fixture
def path_cfg_file():
    return CONFIG_DIR / "controllers" / "path_p_ff.yaml"
