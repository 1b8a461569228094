"""Provenance shared by the study reports and the benchmark report."""

from __future__ import annotations

from importlib import metadata

from fsms_design import __version__
from fsms_design.provenance import PACKAGES, git_commit, package_versions


def test_package_versions_cover_the_list_and_are_not_shared() -> None:
    v = package_versions()
    assert tuple(v) == PACKAGES and len(set(PACKAGES)) == len(PACKAGES)
    assert v["numpy"] == metadata.version("numpy") and v["fsms-design"] == __version__
    v["numpy"] = "tampered"  # a caller's edit must not reach the next report
    assert package_versions()["numpy"] == metadata.version("numpy")


def test_git_commit_is_a_nonempty_line() -> None:
    g = git_commit()
    assert g and "\n" not in g
