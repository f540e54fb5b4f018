"""Search inside a learned model (MuZero): rewards on edges, a discount, unbounded values and
min-max normalised Q, checked by hand on a tiny deterministic MDP, first with a plain numpy
SearchModel and then through ``networks.LearnedModel`` with a hand-set network that encodes the
same MDP. Also Gumbel, root masking, batch independence and subtree reuse with latents."""

import numpy as np
import pytest
import torch
from torch import nn

from engine import RootOutput, SearchModel, StepOutput, gumbel_search, keep_subtree, puct_search
from networks import InitialInference, LearnedModel, MuZeroNet, RecurrentInference

torch.set_num_threads(1)

PLAIN = dict(pb_c_base=None, pb_c_init=1.0, dirichlet_fraction=0.0, temperature=0.0)
GAMMA = 0.9

# The MDP: states 0 (root) .. 3 (a sink), two actions, uniform priors everywhere.
#   0 -a0-> 1 (reward 1)      0 -a1-> 2 (reward 0)
#   1 -a*-> 3 (reward 0)      2 -a0-> 3 (reward 0.5), 2 -a1-> 3 (reward 0)     3 -a*-> 3
# Predicted values V = [0, 0, 2, 0]: state 2 looks good (0.9 * 2 = 1.8 > 1) until it is searched.
TRANSITIONS = np.array([[1, 2], [3, 3], [3, 3], [3, 3]])
REWARDS = np.array([[1.0, 0.0], [0.0, 0.0], [0.5, 0.0], [0.0, 0.0]])
VALUES = np.array([0.0, 0.0, 2.0, 0.0])
LOGITS = np.zeros((4, 2))


class TabularModel:
    """A numpy SearchModel over an explicit MDP (the learned-model shape: rewards on edges, one
    discount, every action allowed inside the tree, no terminals); state per node in an array."""

    def __init__(self, batch_size=1, capacity=16, scale=1.0, transitions=TRANSITIONS,
                 rewards=REWARDS, values=VALUES, logits=LOGITS):
        self.batch_size = batch_size
        self.num_actions = rewards.shape[1]
        self.node_capacity = capacity
        self.values_bounded = False
        self.t, self.r, self.v, self.l = transitions, scale * rewards, scale * values, logits
        self.state = np.zeros((batch_size, capacity), np.int64)

    def root(self, rows):
        s = self.state[rows, 0]
        return RootOutput(prior_logits=self.l[s], value=self.v[s],
                          legal_mask=np.ones((len(rows), self.num_actions), bool))

    def step(self, rows, nodes, actions, children):
        s = self.state[rows, nodes]
        nxt = self.t[s, actions]
        self.state[rows, children] = nxt
        return StepOutput(reward=self.r[s, actions], discount=np.full(len(rows), GAMMA),
                          prior_logits=self.l[nxt], value=self.v[nxt])

    def reindex(self, rows, old_nodes, new_nodes):
        self.state[rows, new_nodes] = self.state[rows, old_nodes]


class TabularNet(nn.Module):
    """A hand-set 'network' for the same MDP: the hidden state is the one-hot state, dynamics is a
    transition matrix per action, reward / value / policy are linear read-outs of the one-hot.
    Observations are one-hot states too, and h is the identity."""

    def __init__(self, transitions=TRANSITIONS, rewards=REWARDS, values=VALUES, logits=LOGITS,
                 scale=1.0):
        super().__init__()
        states, actions = rewards.shape
        self.num_actions = actions
        self.observation_shape = (states,)
        self.hidden_shape = (states,)
        moves = torch.zeros(actions, states, states)
        for s in range(states):
            for a in range(actions):
                moves[a, s, transitions[s, a]] = 1.0
        self.moves = nn.Parameter(moves)  # [A, S, S]
        self.reward = nn.Parameter(torch.tensor(scale * rewards, dtype=torch.float32))  # [S, A]
        self.value = nn.Parameter(torch.tensor(scale * values, dtype=torch.float32))  # [S]
        self.policy = nn.Parameter(torch.tensor(logits, dtype=torch.float32))  # [S, A]

    def initial_inference(self, obs):
        return InitialInference(obs, obs @ self.policy, obs @ self.value, None)

    def recurrent_inference(self, hidden, actions):
        nxt = torch.einsum("ks,kst->kt", hidden, self.moves[actions])
        reward = (hidden @ self.reward).gather(1, actions[:, None]).squeeze(1)
        return RecurrentInference(nxt, reward, None, nxt @ self.policy, nxt @ self.value, None)


def one_hot_states(states, size=4):
    return np.eye(size, dtype=np.float32)[np.asarray(states)]


def learned(batch_size=1, capacity=16, net=None, states=None, legal=None, **kwargs):
    model = LearnedModel(net or TabularNet(), batch_size, capacity, discount=GAMMA, **kwargs)
    model.set_roots(one_hot_states(states if states is not None else [0] * batch_size), legal)
    return model


# Six simulations of PUCT with c = 1 (pb_c_base None), no noise, min-max normalised Q
# (score = (Q - lo) / (hi - lo) + sqrt(N) P / (1 + n), raw Q while hi <= lo; unvisited edges
# take the node's mean value, normalised the same way; ties go to the lower action):
#  1. root N=1, nothing seen: both 0 + 0.5 -> a0. Expand s1 (r 1, v 0). Return 1 + 0.9 * 0 = 1.
#     Q(a0) = 1, bounds [1, 1]. Root mean (0 + 1) / 2 = 0.5.
#  2. root N=2, hi = lo: raw. a0: 1 + 1.414 * 0.5 / 2 = 1.354; a1: 0.5 + 0.707 = 1.207 -> a0.
#     s1 (N=1, mean 0): both 0 + 0.5 -> a0. Expand s3 (r 0, v 0). Edge (s1, a0) Q = 0 -> bounds
#     [0, 1]. Root return 1 + 0.9 * 0 = 1, mean 2/3.
#  3. root N=3: a0: 1 + 1.732 * 0.5 / 3 = 1.289; a1: 2/3 + 0.866 = 1.533 -> a1. Expand s2 (r 0,
#     v 2). Return 0.9 * 2 = 1.8: bounds [0, 1.8]. Root mean (2 + 1.8) / 4 = 0.95.
#  4. root N=4: a0: 1/1.8 + 2 * 0.5 / 3 = 0.889; a1: 1 + 2 * 0.5 / 2 = 1.5 -> a1.
#     s2 (N=1, mean 2): both 2/1.8 + 0.5 -> a0. Expand s3 (r 0.5, v 0). s2 mean (2 + 0.5) / 2 =
#     1.25; root return 0.9 * 0.5 = 0.45, Q(a1) = 0.9 * 1.25 = 1.125, root mean 4.25 / 5 = 0.85.
#  5. root N=5: a0: 0.556 + 2.236 * 0.5 / 3 = 0.928; a1: 1.125/1.8 + 0.373 = 0.998 -> a1.
#     s2 (N=2): a0: 0.5/1.8 + 1.414 * 0.5 / 2 = 0.631; a1: 1.25/1.8 + 0.707 = 1.402 -> a1.
#     Expand s3 (r 0, v 0). s2 mean 2.5 / 3 = 0.833; Q(a1) = 0.75; root mean 4.25 / 6 = 0.708.
#  6. root N=6: a0: 0.556 + 2.449 * 0.5 / 3 = 0.964; a1: 0.75/1.8 + 2.449 * 0.5 / 4 = 0.723 -> a0.
#     s1 (N=2, mean 0): a0: 0 + 0.354; a1: 0 + 0.707 -> a1. Expand s3 (r 0, v 0). Return 1.
#     Root mean (0 + 1 + 1 + 1.8 + 0.45 + 0 + 1) / 7 = 0.75.
HAND = [  # after k simulations: (visits, Q, root value)
    ([1, 0], [1.0, None], 0.5),
    ([2, 0], [1.0, None], 2 / 3),
    ([2, 1], [1.0, 1.8], 0.95),
    ([2, 2], [1.0, 1.125], 0.85),
    ([2, 3], [1.0, 0.75], 4.25 / 6),
    ([3, 3], [1.0, 0.75], 0.75),
]


def check_hand(out, k, scale=1.0):
    visits, q, value = HAND[k - 1]
    assert out.visit_counts[0].tolist() == visits
    for a in range(2):
        if q[a] is None:
            assert np.isnan(out.q_values[0, a])
        else:
            assert out.q_values[0, a] == pytest.approx(scale * q[a])
    assert out.root_value[0] == pytest.approx(scale * value)


@pytest.mark.parametrize("k", range(1, 7))
def test_numpy_model_hand_computed_puct_with_rewards_discount_and_min_max(k):
    out = puct_search(TabularModel(), num_simulations=k, rng=np.random.default_rng(0), **PLAIN)
    check_hand(out, k)


def test_hand_computed_tree_after_six_simulations():
    out = puct_search(TabularModel(), num_simulations=6, rng=np.random.default_rng(0), **PLAIN)
    tree = out.tree
    # Edge statistics sit on the parent: rewards as predicted, the discount on every edge.
    s2 = tree.children_index[0, 0, 1]
    assert tree.children_reward[0, s2].tolist() == [0.5, 0.0]
    assert tree.children_discount[0, 0].tolist() == [GAMMA, GAMMA]
    assert tree.node_value[0, s2] == pytest.approx(2.5 / 3)
    assert tree.raw_value[0, s2] == 2.0
    assert tree.q_min_max[0].tolist() == pytest.approx([0.0, 1.8])
    assert not tree.node_terminal[0].any()


def test_min_max_normalisation_makes_puct_scale_free():
    # Rewards and values times 10: min-max normalised Q gives the same tree and 10x the values;
    # raw Q (what bounded values use) lets the immediate reward of a0 drown the exploration term.
    out = puct_search(TabularModel(scale=10.0), num_simulations=6, rng=np.random.default_rng(0),
                      **PLAIN)
    check_hand(out, 6, scale=10.0)
    raw = puct_search(TabularModel(scale=10.0), num_simulations=6, rng=np.random.default_rng(0),
                      min_max_q=False, **PLAIN)
    assert raw.visit_counts[0].tolist() == [6, 0]


@pytest.mark.parametrize("k", [1, 3, 6])
def test_learned_model_with_hand_set_net_gives_the_same_numbers(k):
    model = learned()
    assert isinstance(model, SearchModel)
    assert model.values_bounded is False  # single agent: min-max normalisation by default
    out = puct_search(model, num_simulations=k, rng=np.random.default_rng(0), **PLAIN)
    check_hand(out, k)
    # The latents are the one-hot states of the nodes: node 1 is s1, the first expansion.
    assert model.latents[0, 1].tolist() == [0.0, 1.0, 0.0, 0.0]


def test_learned_model_scaled_is_scale_free_too():
    model = learned(net=TabularNet(scale=10.0))
    out = puct_search(model, num_simulations=6, rng=np.random.default_rng(0), **PLAIN)
    check_hand(out, 6, scale=10.0)


def test_two_player_learned_model_flips_the_sign_across_turns():
    # Alternating players: discount -1, the child's value is the opponent's. Values are clipped to
    # [-1, 1] (values_bounded), so V(s2) = 2 reads as 1 and Q(root, a1) = 0 - 1 * 1 = -1.
    model = LearnedModel(TabularNet(), 1, 8, num_players=2)
    model.set_roots(one_hot_states([0]))
    assert model.values_bounded is True
    out = puct_search(model, num_simulations=3, rng=np.random.default_rng(0), **PLAIN)
    assert out.tree.children_discount[0, 0].tolist() == [-1.0, -1.0]
    assert out.q_values[0].tolist() == pytest.approx([1.0, -1.0])  # a0: reward 1 - V(s1) 0


def test_gumbel_search_through_the_learned_model():
    # Four arms to four states; only arm 2 pays (reward 1); every value 0, states absorb.
    transitions = np.array([[1, 2, 3, 4]] + [[s] * 4 for s in range(1, 5)])
    rewards = np.zeros((5, 4))
    rewards[0, 2] = 1.0
    net = TabularNet(transitions, rewards, np.zeros(5), np.zeros((5, 4)))
    model = LearnedModel(net, 6, 17, discount=GAMMA)
    model.set_roots(one_hot_states([0] * 6, 5))
    out = gumbel_search(model, num_simulations=16, rng=np.random.default_rng(0),
                        max_considered_actions=4)
    assert (out.action == 2).all()
    assert (out.policy.argmax(axis=1) == 2).all()
    np.testing.assert_allclose(out.policy.sum(axis=1), 1.0)
    assert (out.visit_counts.sum(axis=1) == 16).all()


def test_root_mask_only_at_the_root():
    # Action 0 has a huge prior everywhere, but is illegal at the root: never visited there, and
    # visited inside the tree, where the learned model allows every action.
    logits = np.tile([8.0, 0.0], (4, 1))
    net = TabularNet(logits=logits)
    legal = np.array([[False, True], [True, True]])
    model = learned(2, 32, net=net, legal=legal)
    for search in (puct_search, gumbel_search):
        out = search(model, num_simulations=20, rng=np.random.default_rng(1))
        tree = out.tree
        assert out.visit_counts[0, 0] == 0 and out.policy[0, 0] == 0.0 and out.action[0] == 1
        assert out.visit_counts[1, 0] > 0
        child = tree.children_index[0, 0, 1]
        assert tree.legal[0, child].all()
        assert tree.child_visits(child)[0, 0] > 0
        assert tree.legal[0, 1:tree.num_nodes[0]].all()


def small_muzero(observation_shape=(5,), num_actions=3, seed=0):
    torch.manual_seed(seed)
    return MuZeroNet(observation_shape, num_actions, blocks=1, channels=8, hidden=8,
                     support_size=5, reward_support_size=5).eval()


@pytest.mark.parametrize("shape", [(5,), (2, 3, 3)], ids=["mlp", "conv"])
def test_batch_independence_with_a_muzero_net(shape):
    net = small_muzero(shape)
    gen = np.random.default_rng(0)
    obs = gen.random((4, *shape), np.float32)
    other = obs.copy()
    other[1:] = gen.random((3, *shape), np.float32)
    legal = np.ones((4, 3), bool)
    legal[2, 0] = False

    def run(observations, batch=4):
        model = LearnedModel(net, batch, 31)
        model.set_roots(observations, legal[:batch])
        return puct_search(model, num_simulations=30, rng=np.random.default_rng(0), **PLAIN)

    a, b, alone = run(obs), run(other), run(obs[:1], batch=1)
    np.testing.assert_array_equal(a.visit_counts[0], b.visit_counts[0])
    assert a.root_value[0] == b.root_value[0]
    np.testing.assert_array_equal(a.visit_counts[0], alone.visit_counts[0])
    assert a.root_value[0] == pytest.approx(alone.root_value[0], abs=1e-6)
    assert a.visit_counts[2, 0] == 0


def test_keep_subtree_moves_the_latents_with_the_tree():
    net = small_muzero((2, 3, 3), 3)
    model = LearnedModel(net, 2, 64, num_players=2)
    model.set_roots(np.random.default_rng(0).random((2, 2, 3, 3), np.float32))
    out = puct_search(model, num_simulations=20, rng=np.random.default_rng(0), **PLAIN)
    tree = out.tree
    before = model.latents.clone()
    # The subtree of each row's chosen child, in ascending node order = its new indices.
    expected = []
    for b in range(2):
        nodes = {int(tree.children_index[b, 0, out.action[b]])}
        for n in range(1, tree.num_nodes[b]):
            if tree.parents[b, n] in nodes:
                nodes.add(n)
        expected.append(sorted(nodes))
    kept = keep_subtree(tree, out.action, model, max_kept_nodes=64)
    for b in range(2):
        assert len(expected[b]) > 1  # a real subtree, not just its root
        assert kept.num_nodes[b] == len(expected[b])
        torch.testing.assert_close(model.latents[b, :len(expected[b])],
                                   before[b, expected[b]], rtol=0, atol=0)
    kept_visits = kept.node_visits[:, 0].copy()
    kept_root = model.latents[:, 0].clone()
    more = puct_search(model, num_simulations=10, rng=np.random.default_rng(1), tree=kept, **PLAIN)
    # The kept roots are searched on, not represented afresh (root() is not called for them).
    assert (more.tree.node_visits[:, 0] == kept_visits + 10).all()
    assert torch.equal(model.latents[:, 0], kept_root)
    # Every node's latent is the dynamics of its parent's latent and its action.
    t = more.tree
    for b in range(2):
        n = np.arange(1, t.num_nodes[b])
        with torch.no_grad():
            step = net.recurrent_inference(model.latents[b, t.parents[b, n]],
                                           torch.from_numpy(t.action_from_parent[b, n]).long())
        torch.testing.assert_close(model.latents[b, n], step.hidden, rtol=1e-5, atol=1e-6)
