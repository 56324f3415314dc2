"""The hub: latest values only, readers see each value once, publishing needs no reader."""
from __future__ import annotations

from neucf_hw.view.hub import Hub


def test_reader_sees_only_the_newest_value_once():
    hub = Hub()
    with hub.reader() as r:
        assert r.changed("step") is None
        for i in range(5):
            hub.publish("step", i)  # a reader that did not keep up: older values are dropped
        assert r.changed("step") == 4
        assert r.changed("step") is None
        hub.publish("step", 5)
        assert r.changed("step") == 5


def test_late_reader_gets_the_current_value_and_readers_are_counted():
    hub = Hub()
    hub.publish("trial", "t1")  # nobody watching: stored, nothing else
    assert hub.readers == 0
    a, b = hub.reader(), hub.reader()
    assert hub.readers == 2
    assert a.changed("trial") == "t1" and b.changed("trial") == "t1"
    a.close()
    a.close()  # twice is harmless
    assert hub.readers == 1
    b.close()
    assert hub.readers == 0
    assert hub.latest("trial") == "t1" and hub.get("none") == (0, None)


def test_topics_are_independent():
    hub = Hub()
    r = hub.reader()
    hub.publish("a", 1)
    hub.publish("b", 2)
    assert r.changed("b") == 2 and r.changed("a") == 1
    hub.publish("a", 3)
    assert r.changed("b") is None and r.changed("a") == 3
