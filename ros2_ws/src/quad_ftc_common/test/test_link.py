"""The link impairment model (quad_ftc_common.link), pure: the delay, jitter and loss statistics of
many messages against the values configured, with bounds computed from them (k standard errors of
each estimate, k = 5: a false alarm about once in two million per check), and its validation,
order rules and determinism."""

import math

import numpy as np
import pytest

from quad_ftc_common.link import LinkDirection, LinkParams, TimedQueue
from quad_ftc_common.params import ParamError

pytestmark = pytest.mark.unit

K = 5.0  # standard errors a statistic may be off
N = 40_000  # messages per statistical check
PERIOD = 0.002  # send period of the messages [s] (500 Hz)


def send(params: LinkParams, seed: int = 1, n: int = N, period: float = PERIOD):
    """(send times, arrival times with NaN for lost, the direction) of ``n`` periodic messages."""
    link = LinkDirection(params, seed)
    sent = np.arange(n) * period
    arrived = np.array([link.transmit(float(t)) for t in sent], dtype=float)  # None -> NaN
    return sent, arrived, link


def runs_of(flags: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in ``flags`` that end before its last element."""
    edges = np.diff(np.concatenate(([0], flags.astype(int), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    keep = ends < flags.size  # a run still open at the end is cut short: not a full burst
    return (ends - starts)[keep]


# ----- delay and jitter -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ('distribution', 'kurtosis'),
    [
        ('uniform', 1.8),  # 9/5 for any uniform
        ('normal', 3.0),  # the untruncated normal's, larger than the truncated one's
    ],
)
def test_delay_mean_and_spread_are_the_configured_ones(distribution, kurtosis):
    delay, jitter = 0.010, 0.002
    params = LinkParams(
        delay_s=delay, jitter_s=jitter, jitter_distribution=distribution, reorder=True
    )
    sent, arrived, link = send(params)
    d = arrived - sent
    assert link.counters['delivered'] == N and link.counters['held'] == 0
    assert abs(d.mean() - delay) < K * jitter / math.sqrt(N)
    # standard error of a sample standard deviation: sigma sqrt((kurtosis - 1) / (4 n))
    assert abs(d.std(ddof=1) - jitter) < K * jitter * math.sqrt((kurtosis - 1.0) / (4.0 * N))
    assert d.min() >= 0.0


def test_uniform_jitter_fills_its_stated_range():
    delay, jitter = 0.005, 0.001
    half = math.sqrt(3.0) * jitter  # U[-a, a] has standard deviation a / sqrt(3)
    sent, arrived, _ = send(LinkParams(delay_s=delay, jitter_s=jitter, reorder=True))
    j = arrived - sent - delay
    assert j.min() >= -half - 1e-12 and j.max() <= half + 1e-12
    # it reaches the ends: P(no draw in the outer 1 % of either end) = 0.99^N, nil
    assert j.min() < -0.98 * half and j.max() > 0.98 * half
    # flat: a quarter of the draws per quarter of the range (binomial bound)
    quarter = np.histogram(j, bins=4, range=(-half, half))[0] / N
    assert np.all(np.abs(quarter - 0.25) < K * math.sqrt(0.25 * 0.75 / N))


def test_normal_jitter_is_truncated_at_three_of_its_sigmas_and_bell_shaped():
    delay, jitter = 0.010, 0.002
    params = LinkParams(delay_s=delay, jitter_s=jitter, jitter_distribution='normal', reorder=True)
    sent, arrived, _ = send(params)
    j = (arrived - sent - delay) / jitter  # in units of the configured sigma
    # the draw z of N(0,1) is truncated at |z| <= 3 and scaled by 1/c, c its truncated std
    phi3 = math.exp(-4.5) / math.sqrt(2.0 * math.pi)
    c = math.sqrt(1.0 - 2.0 * 3.0 * phi3 / math.erf(3.0 / math.sqrt(2.0)))
    assert np.abs(j).max() <= 3.0 / c + 1e-9
    # P(|J| <= sigma) = P(|z| <= c | |z| <= 3)
    inside = math.erf(c / math.sqrt(2.0)) / math.erf(3.0 / math.sqrt(2.0))
    frac = np.mean(np.abs(j) <= 1.0)
    assert abs(frac - inside) < K * math.sqrt(inside * (1 - inside) / N)


def test_a_fixed_delay_without_jitter_is_exact():
    sent, arrived, _ = send(LinkParams(delay_s=0.0125), n=1000)
    np.testing.assert_array_equal(arrived, sent + 0.0125)


def test_fifo_holds_a_message_behind_an_earlier_one_and_reorder_lets_it_overtake():
    # jitter range 2 sqrt(3) 2 ms = 6.9 ms > the 2 ms send period: draws cross
    fifo = LinkParams(delay_s=0.004, jitter_s=0.002)
    sent, arrived, link = send(fifo, n=5000)
    assert np.all(np.diff(arrived) >= 0.0)  # order kept
    assert link.counters['held'] > 0 and link.counters['overtaken'] == 0
    # a held message leaves with the one before it, never before its own drawn arrival
    assert np.all(arrived - sent >= 0.004 - math.sqrt(3.0) * 0.002 - 1e-12)
    same_seed = LinkParams(delay_s=0.004, jitter_s=0.002, reorder=True)
    sent, drawn, link = send(same_seed, n=5000)
    assert np.any(np.diff(drawn) < 0.0) and link.counters['overtaken'] > 0
    assert link.counters['held'] == 0
    # FIFO arrival = the running maximum of the drawn arrivals (a = max(s + d, a_prev))
    np.testing.assert_array_equal(arrived, np.maximum.accumulate(drawn))


def test_fifo_and_reorder_agree_when_the_jitter_range_is_below_the_send_period():
    a = send(LinkParams(delay_s=0.003, jitter_s=0.0005), n=5000)
    b = send(LinkParams(delay_s=0.003, jitter_s=0.0005, reorder=True), n=5000)
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2].counters['held'] == 0 == b[2].counters['overtaken']


# ----- loss -------------------------------------------------------------------------------------
@pytest.mark.parametrize('p', [0.01, 0.2, 0.5])
def test_bernoulli_loss_rate_is_the_configured_one(p):
    _, arrived, link = send(LinkParams(loss_model='bernoulli', loss_prob=p))
    lost = np.isnan(arrived)
    assert link.counters['lost'] == lost.sum() and link.counters['sent'] == N
    assert abs(lost.mean() - p) < K * math.sqrt(p * (1 - p) / N)
    # independent: P(lost | previous lost) is p too
    after_loss = lost[1:][lost[:-1]]
    assert abs(after_loss.mean() - p) < K * math.sqrt(p * (1 - p) / after_loss.size)


def ge_params(p, r, h_good=0.0, h_bad=1.0) -> LinkParams:
    return LinkParams(
        loss_model='gilbert_elliott',
        ge_p_good_bad=p,
        ge_p_bad_good=r,
        ge_loss_good=h_good,
        ge_loss_bad=h_bad,
    )


@pytest.mark.parametrize(
    ('p', 'r', 'h_good', 'h_bad'),
    [(0.01, 0.25, 0.0, 1.0), (0.05, 0.5, 0.0, 1.0), (0.02, 0.1, 0.01, 0.7)],
)
def test_gilbert_elliott_stationary_loss_rate(p, r, h_good, h_bad):
    params = ge_params(p, r, h_good, h_bad)
    _, arrived, _ = send(params)
    bad = p / (p + r)  # stationary P(bad) of the chain
    rate = (1 - bad) * h_good + bad * h_bad
    assert params.loss_rate() == pytest.approx(rate, rel=1e-12)
    # variance of the mean of h(X_n) for a two-state chain with eigenvalue lam = 1 - p - r:
    # (h_bad - h_good)^2 pi(1 - pi) (1 + lam) / (1 - lam), plus the per-message Bernoulli part
    lam = 1.0 - p - r
    var = (h_bad - h_good) ** 2 * bad * (1 - bad) * (1 + lam) / (1 - lam)
    var += (1 - bad) * h_good * (1 - h_good) + bad * h_bad * (1 - h_bad)
    assert abs(np.isnan(arrived).mean() - rate) < K * math.sqrt(var / N)


@pytest.mark.parametrize(('p', 'r'), [(0.02, 0.25), (0.05, 0.6)])
def test_gilbert_elliott_bursts_are_geometric_with_mean_one_over_p_bad_good(p, r):
    _, arrived, link = send(ge_params(p, r), n=4 * N)
    bursts = runs_of(np.isnan(arrived))
    n = bursts.size
    assert n > 500
    assert link.counters['bursts'] in (n, n + 1)  # (+1: a burst still open at the end)
    # geometric: mean 1/r, variance (1 - r)/r^2
    assert abs(bursts.mean() - 1.0 / r) < K * math.sqrt((1 - r) / r**2 / n)
    for k in (1, 2, 3):
        pk = (1 - r) ** (k - 1) * r
        assert abs(np.mean(bursts == k) - pk) < K * math.sqrt(pk * (1 - pk) / n), k
    assert link.counters['longest_burst'] >= bursts.max()
    # and the gaps between bursts (stays in the good state) are geometric with mean 1/p
    gaps = runs_of(~np.isnan(arrived))[1:]  # the first starts with the chain, not after a burst
    assert abs(gaps.mean() - 1.0 / p) < K * math.sqrt((1 - p) / p**2 / gaps.size)


def test_a_chain_that_never_leaves_good_loses_at_the_good_rate():
    params = ge_params(0.0, 0.0, h_good=0.1, h_bad=1.0)
    assert params.loss_rate() == 0.1
    _, arrived, _ = send(params)
    assert abs(np.isnan(arrived).mean() - 0.1) < K * math.sqrt(0.09 / N)


# ----- determinism ------------------------------------------------------------------------------
def test_the_same_seed_gives_the_same_link_and_another_seed_another():
    params = LinkParams(
        delay_s=0.01,
        jitter_s=0.003,
        jitter_distribution='normal',
        loss_model='gilbert_elliott',
        ge_p_good_bad=0.05,
        ge_p_bad_good=0.3,
    )
    a, b, c = (send(params, seed=s, n=3000)[1] for s in (7, 7, 8))
    np.testing.assert_array_equal(a, b)  # NaN at the same places, equal arrivals
    assert not np.array_equal(np.isnan(a), np.isnan(c))
    # a SeedSequence works as the seed too, the same as its int entropy
    d = [LinkDirection(params, np.random.SeedSequence(7)).transmit(0.0) for _ in range(2)]
    assert d[0] == d[1] == LinkDirection(params, 7).transmit(0.0)


def test_the_loss_pattern_of_a_seed_does_not_depend_on_the_delay_settings():
    lossy = {'loss_model': 'bernoulli', 'loss_prob': 0.2}
    a = send(LinkParams(**lossy), seed=3, n=3000)[1]
    b = send(LinkParams(delay_s=0.02, jitter_s=0.005, **lossy), seed=3, n=3000)[1]
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))


# ----- parameters -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ('mapping', 'match'),
    [
        ({'delay_s': -0.001}, r'link: delay_s=-0\.001 is invalid; accepted: a number >= 0'),
        ({'jitter_s': -1.0}, r'link: jitter_s=-1\.0 is invalid'),
        ({'delay_s': 0.001, 'jitter_s': 0.001}, r'jitter_s=0\.001 .*at most delay_s / 1\.732'),
        (
            {'delay_s': 0.001, 'jitter_s': 0.0004, 'jitter_distribution': 'normal'},
            r'at most delay_s / 3\.04',
        ),
        ({'jitter_distribution': 'pareto'}, r"jitter_distribution='pareto' .*'uniform' or"),
        ({'loss_model': 'random'}, r"loss_model='random' .*'none' or 'bernoulli' or"),
        ({'loss_prob': 1.5}, r'loss_prob=1\.5 is invalid; accepted: a probability in \[0, 1\]'),
        ({'ge_p_bad_good': -0.1}, r'ge_p_bad_good=-0\.1'),
        ({'ge_loss_bad': 2.0}, r'ge_loss_bad=2\.0'),
        ({'delay': 0.01}, r"link: unknown parameter\(s\) \['delay'\]"),
        ({'reorder': 1}, r'reorder=1 must be true or false'),
    ],
)
def test_bad_parameters_are_one_line_errors(mapping, match):
    with pytest.raises(ParamError, match=match) as info:
        LinkParams.from_mapping(mapping)
    assert '\n' not in str(info.value)


def test_impaired_and_loss_rate():
    assert not LinkParams().impaired
    assert not LinkParams(loss_model='bernoulli', loss_prob=0.0).impaired
    assert not LinkParams(loss_model='gilbert_elliott').impaired  # p(good->bad) = 0
    assert LinkParams(delay_s=1e-4).impaired
    assert LinkParams(loss_model='bernoulli', loss_prob=0.1).loss_rate() == 0.1
    assert LinkParams(loss_model='none', loss_prob=0.1).loss_rate() == 0.0  # model off
    assert ge_params(0.1, 0.3).loss_rate() == pytest.approx(0.25)


def test_send_times_must_not_decrease():
    link = LinkDirection(LinkParams(delay_s=0.001), 0)
    assert link.transmit(1.0) == 1.001
    assert link.transmit(1.0) == 1.001  # equal times are fine (a re-send in the same instant)
    with pytest.raises(ValueError, match='send time 0.5 s is before the previous one 1.0 s'):
        link.transmit(0.5)


def test_timed_queue_releases_in_arrival_order_then_push_order():
    q = TimedQueue()
    for arrival, item in [(3.0, 'c'), (1.0, 'a'), (2.0, 'b1'), (2.0, 'b2')]:
        q.push(arrival, item)
    assert len(q) == 4 and q.next_arrival() == 1.0
    assert q.pop_due(0.5) == []
    assert q.pop_due(2.0) == [(1.0, 'a'), (2.0, 'b1'), (2.0, 'b2')]
    assert q.next_arrival() == 3.0 and q.pop_due(10.0) == [(3.0, 'c')]
    assert q.next_arrival() is None and len(q) == 0


# ----- the link node's settings (pure) ----------------------------------------------------------
def test_prefixes_are_ros_namespaces_and_join_table_topics():
    from quad_ftc_common.link import prefixed, valid_prefix

    for good in ('', '/', 'link/controller', '/ctrl', '_a/b2'):
        assert valid_prefix(good), good
    for bad in ('a//b', 'ns/', '2ns', 'a b', 'a/-b'):
        assert not valid_prefix(bad), bad
    assert prefixed('', 'imu') == 'imu'  # relative: under the node's namespace
    assert prefixed('/', 'imu') == '/imu'
    assert prefixed('link/controller', 'rotors/thrust_cmd') == 'link/controller/rotors/thrust_cmd'
    assert prefixed('/ctrl', 'imu') == '/ctrl/imu'


@pytest.mark.parametrize(
    ('mapping', 'match'),
    [
        ({'controller_prefix': ''}, r"controller_prefix='' .*other than plant_prefix=''"),
        ({'plant_prefix': 'x/'}, r"plant_prefix='x/' is invalid"),
        ({'control_qos': 'fast'}, r"control_qos='fast' .*'reliable' or 'best_effort'"),
        ({'seed': -1}, r'seed=-1 is invalid'),
        ({'diagnostics_period_s': 0.0}, r'diagnostics_period_s=0\.0 is invalid'),
    ],
)
def test_relay_settings_are_validated_in_one_line(mapping, match):
    from quad_ftc_common.link import LinkRelaySettings

    with pytest.raises(ParamError, match=match) as info:
        LinkRelaySettings.from_mapping(mapping)
    assert '\n' not in str(info.value)


def test_each_direction_has_its_own_stream_of_the_seed():
    from quad_ftc_common.link import direction_seeds

    lossy = LinkParams(loss_model='bernoulli', loss_prob=0.5)
    imu_a, cmd_a = (send(lossy, seed=s, n=200)[1] for s in direction_seeds(5))
    imu_b, _ = (send(lossy, seed=s, n=200)[1] for s in direction_seeds(5))
    np.testing.assert_array_equal(imu_a, imu_b)  # deterministic
    assert not np.array_equal(np.isnan(imu_a), np.isnan(cmd_a))  # not the same draws
