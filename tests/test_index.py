"""The results index is what ``make index`` builds from the studies' own headers (issue 33)."""

import pytest

from conftest import RESULTS
from project.index import AREAS, build_index, read_header, studies


def test_the_committed_index_is_up_to_date():
    assert (RESULTS / "README.md").read_text() == build_index(RESULTS), (
        "results/README.md is out of date: run `make index`"
    )


def test_results_follow_one_scheme_and_every_study_has_a_header():
    top = {p.name for p in RESULTS.iterdir()}
    assert top <= {"README.md", "guard", *AREAS}, f"results/ holds {sorted(top)}"
    for folders in studies(RESULTS).values():
        for folder in folders:
            for entry in read_header(folder / "README.md"):
                assert entry["commit"] and entry["command"] and entry["machine"], folder
    for area in AREAS:  # nothing beside the studies' folders
        assert all(p.is_dir() for p in (RESULTS / area).iterdir()), area


def test_a_header_that_is_not_yaml_is_one_line_naming_the_file(tmp_path):
    from project.index import read_header

    readme = tmp_path / "README.md"
    readme.write_text("<!-- index\n- files: a\n  commit: x (8: y), z\n-->\n# study\n")
    with pytest.raises(ValueError, match=r"README.md: the index header is not YAML \(header line"):
        read_header(readme)


def test_a_missing_results_folder_or_a_readme_that_is_not_utf8_is_one_named_error(tmp_path):
    with pytest.raises(ValueError, match="is not a folder of results"):
        build_index(tmp_path / "nowhere")
    readme = tmp_path / "README.md"
    readme.write_bytes(b"\xff\xfe<!-- index")
    with pytest.raises(ValueError, match=r"README.md is not UTF-8 text"):
        read_header(readme)
