"""users.layout: the paper's uniform users, or tight groups (mission_configs/clustered.yaml)."""

import numpy as np
import pytest

from acr_flight import model
from acr_flight.config import ConfigError, load_config
from helpers import ROOT, group_spread_m

CLUSTERED = ROOT / "mission_configs" / "clustered.yaml"


def test_clustered_users_lie_in_their_groups():
    cfg = load_config(CLUSTERED)
    p = model.MdpParams.from_config(cfg)
    assert cfg.users.layout == "clustered" and p.user_clusters == 4
    users, _ = model.sample_layout(p, np.random.default_rng(0), 200)
    assert users.shape == (200, 25, 2)
    assert (users >= 0).all() and (users <= [p.width_m, p.height_m]).all()
    group = np.arange(p.num_users) % p.user_clusters
    spreads = []
    for g in range(p.user_clusters):
        members = users[:, group == g]
        spreads.append(np.linalg.norm(members - members.mean(1, keepdims=True), axis=-1))
    spread = np.concatenate(spreads, axis=1)
    # Gaussian offsets of sigma per axis: the distance to the group mean is about sigma*sqrt(pi/2).
    assert np.median(spread) == pytest.approx(p.cluster_sigma_m * np.sqrt(np.pi / 2), rel=0.3)
    assert np.quantile(spread, 0.99) < 4 * p.cluster_sigma_m
    uniform, _ = model.sample_layout(model.MdpParams.from_config(load_config(None)), np.random.default_rng(0), 200)
    assert np.median(np.linalg.norm(uniform - uniform.mean(1, keepdims=True), axis=-1)) > 5 * np.median(spread)


def test_a_mixed_layout_groups_each_world_s_users_with_the_share_s_probability():
    mixed = load_config(None, users__layout="mixed", users__clusters__share=0.3)
    assert mixed.model_dump()["users"]["clusters"]["share"] == 0.3  # a mixed config's digest holds its share
    p = model.MdpParams.from_config(mixed)
    users, _ = model.sample_layout(p, np.random.default_rng(1), 2000)
    spread = group_spread_m(p, users)
    grouped = spread < 4 * p.cluster_sigma_m
    assert (spread[grouped] < 2 * p.cluster_sigma_m).all() and (spread[~grouped] > 5 * p.cluster_sigma_m).all()
    assert grouped.mean() == pytest.approx(0.3, abs=0.04)
    clustered = model.MdpParams.from_config(load_config(CLUSTERED))
    assert clustered.clustered_share == 1.0 and "share" not in load_config(CLUSTERED).model_dump()["users"]["clusters"]


def test_uniform_layout_is_the_papers_draw_and_keeps_its_digest():
    cfg = load_config(None)
    p = model.MdpParams.from_config(cfg)
    users, _ = model.sample_layout(p, np.random.default_rng(3), 2)
    np.testing.assert_array_equal(users, np.random.default_rng(3).random((2, 25, 2)) * [p.width_m, p.height_m])
    assert "layout" not in cfg.model_dump()["users"]  # configs from before the option keep their digest
    assert load_config(CLUSTERED).digest() != cfg.digest()


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"users__clusters__count": 3}, "read only with users.layout: clustered or mixed"),
        ({"users__layout": "clustered", "users__clusters__share": 0.5}, "read only with users.layout: mixed"),
        ({"users__layout": "mixed", "users__clusters__share": 1.5}, "users.clusters.share"),
        ({"users__layout": "clustered", "users__clusters__count": 26}, "exceeds users.num_users"),
        ({"users__layout": "clustered", "users__clusters__margin_m": 1200.0}, "under half the map"),
        ({"users__layout": "rings"}, "users.layout"),
        ({"users__layout": "clustered", "users__clusters__sigma_m": 0.0}, "users.clusters.sigma_m"),
    ],
)
def test_bad_layouts_are_refused_with_the_field_named(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(None, **overrides)
