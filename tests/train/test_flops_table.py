"""``acr flops``: computed from the modules, summed per scheme, printed beside Table III."""

import json

from acr_flight.learn import flops
from acr_flight.learn.networks import PolicyNet
from helpers import acr


def test_json_keys_and_scheme_sums():
    r = acr("flops", "--json")
    assert r.returncode == 0, r.stderr
    t = json.loads(r.stdout)
    assert {"commnet", "dnn", "proposed", "comp1", "comp2"} <= set(t)
    assert t["proposed"] == t["commnet"] + 3 * t["dnn"]
    assert t["comp1"] == 4 * t["commnet"] and t["comp2"] == 4 * t["dnn"]
    assert t["comp2"] < t["proposed"] < t["comp1"]  # the paper's order


def test_numbers_come_from_the_modules():
    narrow = flops.flops_table(158, 4, hidden=64)
    wide = flops.flops_table(158, 4, hidden=128)
    assert wide["dnn"] > narrow["dnn"] and wide["commnet"] > narrow["commnet"]
    # By hand for the DNN: 2*in*out + out per Linear, 64 per ReLU, 3 per softmax output.
    lin = [(158, 64), (64, 64), (64, 64), (64, 64), (64, 64), (64, 10)]
    assert narrow["dnn"] == sum(2 * i * o + o for i, o in lin) + 5 * 64 + 30
    # CommNet adds C (2*64*64, no bias), the sum H h + C comm (64) and the mean over 3 messages (3*64).
    assert narrow["commnet"] - narrow["dnn"] == 2 * 64 * 64 + 64 + 3 * 64
    assert flops.policy_flops(PolicyNet(10, 10, communicates=False), 4) < narrow["dnn"]


def test_table_printed_beside_the_papers():
    r = acr("flops")
    assert r.returncode == 0
    assert "222,521" in r.stdout and "890,084" in r.stdout and "1.227" in r.stdout


def test_paper_architecture_reproduces_table_iii_within_one_percent():
    r = acr("flops", "--architecture", "paper", "--json")
    assert r.returncode == 0, r.stderr
    t = json.loads(r.stdout)
    for k, paper in flops.PAPER.items():
        assert abs(t[k] / paper - 1) < 0.01, (k, t[k], paper)
    # docs/model.md's arithmetic: seven Linear layers give 128 D + 43,048, and each of the L
    # communication layers adds 2 H^2 + M H.
    d, h, m = t["obs_dim"], t["hidden"], t["num_agents"]
    assert t["dnn"] == 2 * h * d + 43_048 and t["commnet"] - t["dnn"] == t["comm_layers"] * (2 * h * h + m * h)
    assert (t["comm_layers"], t["dense_layers"]) == (5, 7)


def test_each_communication_layer_adds_its_matrix_and_its_mean():
    one, four = (flops.flops_table(163, 4, comm_layers=k) for k in (1, 4))
    assert one["dnn"] == four["dnn"] == 2 * 64 * 163 + 34_728  # the DNN does not communicate
    assert four["commnet"] - one["commnet"] == 3 * (2 * 64 * 64 + 4 * 64)
