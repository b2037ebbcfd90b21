import pytest

from beliefbot.robot import RobotURLError, open_robot, register_scheme, split_query, split_url


def test_split_url_and_query():
    assert split_url("sim:tutorial?seed=3") == ("sim", "tutorial?seed=3")
    assert split_url("TCP://127.0.0.1:8101") == ("tcp", "//127.0.0.1:8101")
    assert split_query("tutorial?seed=3&sonar_sigma=0.02") == ("tutorial", {"seed": "3", "sonar_sigma": "0.02"})


@pytest.mark.parametrize("url", ["", "tutorial", "sim:", "1x:foo"])
def test_malformed_urls_list_the_schemes(url):
    with pytest.raises(RobotURLError, match=r"malformed robot URL.*replay:PATH"):
        open_robot(url)


def test_unknown_scheme_lists_the_schemes():
    with pytest.raises(RobotURLError, match=r"unknown robot URL scheme 'gopher'.*replay:"):
        open_robot("gopher://x")


def test_registered_scheme_gets_the_url_and_options():
    seen = {}

    def factory(url, **kwargs):
        seen.update(url=url, **kwargs)
        return "robot"

    register_scheme("testbot", factory, "testbot:NAME")
    assert open_robot("testbot:abc", speed=2) == "robot"
    assert seen == {"url": "testbot:abc", "speed": 2}
