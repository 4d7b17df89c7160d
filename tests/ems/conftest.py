"""Shared by the ems tests: study files written into the test's temporary folder."""
import pytest


@pytest.fixture
def study_file(tmp_path):
    """``study_file(text, name="s.toml")``: the path of a study file with ``text``."""
    def write(text: str, name: str = "s.toml"):
        f = tmp_path / name
        f.write_text(text)
        return f

    return write
