"""experiments.common.check_writable: refuses what cannot become a writable
folder, and creates nothing either way."""

import pytest

from vlwip_jax.experiments.common import RequestError, check_writable


def test_a_new_folder_below_a_writable_one_is_accepted_and_not_created(tmp_path):
    check_writable(tmp_path / "a" / "b")
    assert not (tmp_path / "a").exists()


def test_a_folder_below_a_file_is_refused(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(RequestError, match="not a folder"):
        check_writable(tmp_path / "file" / "out")
