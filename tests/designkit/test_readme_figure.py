"""The README shows the report figure: every picture it links exists, is a PNG, and is the query it names."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_readme_pictures_exist_and_show_the_query_it_gives():
    text = (ROOT / "README.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links, "the README shows no picture"
    for link in links:
        path = ROOT / link
        assert path.is_file(), f"{link} is missing"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{link} is not a PNG"
    report = [link for link in links if "report_" in link]
    assert report, "the README does not show the report figure"
    # the figure's name carries its query, which must be the one of the report command shown beside it
    r_star, theta, phi = re.search(r"report_r([\d.]+)_theta([\d.]+)_phi([\d.]+)\.png", report[0]).groups()
    command = re.search(r"designkit report --r-star ([\d.]+) --theta ([\d.]+) --phi ([\d.]+)", text).groups()
    assert (r_star, theta, phi) == command
