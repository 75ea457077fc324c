"""matching.quality: the ground-truth-free signals and the doubtful flag."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from unispec_torch.errors import ConfigError
from unispec_torch.matching import MatcherConfig
from unispec_torch.matching.quality import MatchQuality, assess_match


class _Descriptor:
    def __init__(self, value):
        self.value, self.calls = value, []

    def of_vertices(self, source, target):
        self.calls.append((np.asarray(source), np.asarray(target)))
        return self.value


def _pair(margin, families=2, descriptor=0.05):
    anchors = SimpleNamespace(twin_margin=margin, num_families=families)
    source = SimpleNamespace(samples=np.arange(10))
    return SimpleNamespace(anchors=anchors, source=source, descriptor=_Descriptor(descriptor))


def test_clear_match_is_not_doubtful():
    pair = _pair(0.5)
    matches = np.arange(10)
    matches[3] = -1
    quality = assess_match(pair, matches, 0.88, MatcherConfig())
    assert not quality.doubtful and quality.reasons == []
    assert quality.twin_margin == 0.5 and quality.num_families == 2
    assert quality.descriptor_agreement == pytest.approx(0.95)
    assert quality.matched_fraction == 0.9
    assert "twin margin 0.50" in quality.summary()
    source, target = pair.descriptor.calls[0]
    assert len(source) == len(target) == 10  # the descriptor drops the -1 itself


@pytest.mark.parametrize(
    "margin, descriptor, orientation, reason",
    [
        (0.05, 0.05, 0.88, "beat a twin"),
        (math.nan, 0.5, 0.88, "mean curvature"),
        (math.nan, 0.05, 0.2, "orientation agreement 0.20"),
        (math.nan, 0.3, 0.7, "both weak"),  # each above its own threshold, together doubtful
    ],
)
def test_each_signal_can_raise_a_doubt(margin, descriptor, orientation, reason):
    quality = assess_match(
        _pair(margin, descriptor=descriptor), np.arange(10), orientation, MatcherConfig()
    )
    assert quality.doubtful and any(reason in r for r in quality.reasons)
    assert quality.summary().startswith("DOUBTFUL")


def test_one_weak_signal_alone_is_no_doubt():
    """The joint rule needs both: orientation 0.7 with curvature 0.9, or 0.85 with 0.7."""
    for descriptor, orientation in ((0.1, 0.7), (0.3, 0.85)):
        quality = assess_match(
            _pair(math.nan, descriptor=descriptor), np.arange(10), orientation, MatcherConfig()
        )
        assert not quality.doubtful, quality.reasons
    # a curvature agreement below its own threshold gives one reason, not the joint one too
    quality = assess_match(_pair(math.nan, descriptor=0.5), np.arange(10), 0.7, MatcherConfig())
    assert len(quality.reasons) == 1 and "mean curvature" in quality.reasons[0]
    nan = assess_match(_pair(math.nan, descriptor=math.nan), np.arange(10), 0.7, MatcherConfig())
    assert not nan.doubtful  # no curvature measured: the joint rule has nothing to join
    off = MatcherConfig(doubt_joint_orientation=0.0)
    quality = assess_match(_pair(math.nan, descriptor=0.3), np.arange(10), 0.7, off)
    assert not quality.doubtful


def test_single_family_and_no_descriptor_give_nan_not_doubt():
    pair = _pair(math.nan, families=1)
    pair.descriptor = None
    quality = assess_match(pair, np.arange(10), 0.9, MatcherConfig())
    assert not quality.doubtful and math.isnan(quality.descriptor_agreement)
    assert quality.summary() == "no twin test"


def test_thresholds_are_checked():
    with pytest.raises(ConfigError, match="doubt_twin_margin"):
        MatcherConfig(doubt_twin_margin=1.5)
    with pytest.raises(ConfigError, match="dense_eigenpairs"):
        MatcherConfig(dense_eigenpairs=0)
    with pytest.raises(ConfigError, match="doubt_joint_descriptor_agreement"):
        MatcherConfig(doubt_joint_descriptor_agreement=-0.1)
    with pytest.raises(ConfigError, match="doubt_dense_stray"):
        MatcherConfig(doubt_dense_stray=0.0)
    assert MatcherConfig(doubt_dense_stray=None).doubt_dense_stray is None


def test_a_real_match_carries_its_quality():
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.mesh.synthetic import synthetic_pair

    result = ShapeMatcher(num_samples=40, num_eigenpairs=30).match(*synthetic_pair(0, resolution=0))
    assert result.quality is not None and result.quality.num_families >= 1
    assert 0.5 < result.quality.descriptor_agreement <= 1.0
    assert result.doubtful == result.quality.doubtful
    assert "curvature agreement" in result.summary()


def test_learned_preset_runs_the_shipped_features():
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.mesh.synthetic import synthetic_pair

    matcher = ShapeMatcher("learned", num_samples=40, num_eigenpairs=30)
    prepared = matcher.prepare(synthetic_pair(0, resolution=0)[0])
    assert prepared.hks.shape == (40, 64) and np.isfinite(prepared.hks).all()
    assert prepared.vertex_features.shape == (prepared.mesh.num_vertices, 64)
    assert np.array_equal(prepared.hks, prepared.vertex_features[prepared.samples])
    result = matcher.match(prepared, prepared)
    assert (result.matches >= 0).mean() > 0.8
    with pytest.raises(ConfigError, match="features"):
        ShapeMatcher(features="wks")
    with pytest.raises(ConfigError, match="dense_descriptor_weight"):
        ShapeMatcher("learned", dense_descriptor_weight=0.0)


def test_learned_features_join_the_dense_search(monkeypatch):
    """The dense step of the learned preset searches the spectral coordinates and the learned
    features together (``dense_descriptor_weight``); None leaves it spectral only, and an HKS
    preparation computes no per-vertex features (the dense step does, on demand)."""
    from unispec_torch.dense import dense_from_match
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.mesh.synthetic import synthetic_pair

    pair = synthetic_pair(1, resolution=1)
    result = ShapeMatcher("learned", num_samples=60).match(*pair)
    fused = dense_from_match(result)
    spectral = dense_from_match(result, descriptors=None)
    result.config = replace(result.config, dense_descriptor_weight=None)
    assert np.array_equal(dense_from_match(result), spectral)
    assert not np.array_equal(fused, spectral)
    # the synthetic pair shares its vertex order (an animal: far from the features' training
    # people, so this checks sanity; FAUST_r has the evidence, docs/results.md)
    target = pair[1]
    errors = [np.linalg.norm(target.vertices[m] - target.vertices, axis=1).mean()
              / np.sqrt(target.area) for m in (fused, spectral)]
    assert errors[0] < 0.02 and errors[0] < 1.5 * errors[1]  # 0.0095 and 0.0081 here
    assert ShapeMatcher(num_samples=60).prepare(pair[0]).vertex_features is None
    # the config's weight reaches the dense step, a caller's own weight wins
    import unispec_torch.dense.from_match as from_match

    seen, levels = [], []
    real = from_match.dense_correspondence

    def spy(*args, **kwargs):
        seen.append((kwargs.get("descriptors"), kwargs.get("descriptor_weight")))
        levels.append(kwargs.get("descriptor_levels"))
        return real(*args, **kwargs)

    monkeypatch.setattr(from_match, "dense_correspondence", spy)
    # one dense map per call: no second one for reversed regions
    result.config = replace(result.config, dense_descriptor_weight=3.0, dense_bijective=True,
                            dense_reversed_below=None)
    dense_from_match(result)
    dense_from_match(result, descriptor_weight=0.5)
    assert [w for _, w in seen] == [3.0, 0.5]
    assert seen[0][0][0].shape == (len(fused), 64)
    # and they join the ZoomOut levels unless the config says otherwise
    result.config = replace(result.config, dense_descriptor_levels=False)
    dense_from_match(result)
    assert levels == [True, True, False]
    # dense_descriptors=None: spectral only, whatever the prepared shapes carry
    result.config = replace(result.config, features="hks", dense_descriptors=None)
    seen.clear()
    dense_from_match(result)
    assert seen == [(None, None)]


def test_hks_matches_get_learned_features_for_the_dense_step_only(monkeypatch, tmp_path):
    """``dense_descriptors="learned"`` (the default): an HKS match's dense step computes the
    learned features once per prepared shape and searches with them; the sample-level
    stages never see them. ``prepare_dense`` computes them in stage 1; ``paper`` has none."""
    from unispec_torch.dense import dense_from_match
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.matching import prepare as prepare_module
    from unispec_torch.mesh.synthetic import synthetic_pair

    pair = synthetic_pair(1, resolution=1)
    matcher = ShapeMatcher(num_samples=60, dense_reversed_below=None, dense_bijective=True)
    source, target = (matcher.prepare(mesh) for mesh in pair)
    assert source.vertex_features is None and source.hks.shape[1] == 16  # HKS samples
    result = matcher.match(source, target)
    calls = []
    real = prepare_module._learned_features
    monkeypatch.setattr(prepare_module, "_learned_features",
                        lambda mesh, cfg, operators=None: calls.append(mesh) or real(
                            mesh, cfg, operators))
    fused = dense_from_match(result)
    assert len(calls) == 2  # once per shape
    assert source.vertex_features.shape == (source.mesh.num_vertices, 64)
    assert np.array_equal(dense_from_match(result), fused) and len(calls) == 2  # kept
    spectral = dense_from_match(result, descriptors=None)
    assert not np.array_equal(fused, spectral)
    errors = [np.linalg.norm(pair[1].vertices[m] - pair[1].vertices, axis=1).mean()
              / np.sqrt(pair[1].area) for m in (fused, spectral)]
    assert errors[0] < 0.02 and errors[0] < 1.5 * errors[1]
    # no weight: no features at all
    result.config = replace(result.config, dense_descriptor_weight=None)
    assert np.array_equal(dense_from_match(result), spectral) and len(calls) == 2
    # another checkpoint: its own features, the prepared shape keeps the first ones
    import shutil

    from unispec_torch.learning import pretrained_path

    other = shutil.copy(pretrained_path(), tmp_path / "copy.pt")
    kept = source.vertex_features
    result.config = replace(result.config, dense_descriptor_weight=0.5, weights=str(other))
    assert np.array_equal(dense_from_match(result), fused) and len(calls) == 4
    assert source.vertex_features is kept and source.features_weights is None
    dense_from_match(result)
    assert len(calls) == 4  # kept on the result
    # prepare_dense: computed in stage 1, so the dense step computes none
    staged_matcher = ShapeMatcher(num_samples=60, prepare_dense=True, dense_reversed_below=None,
                                  dense_bijective=True)
    staged = staged_matcher.prepare(pair[0])
    assert len(calls) == 5 and staged.vertex_features.shape == (staged.mesh.num_vertices, 64)
    assert "dense features" in staged.timings and staged.hks.shape[1] == 16
    dense_from_match(staged_matcher.match(staged, staged))
    assert len(calls) == 5
    assert ShapeMatcher("paper", num_samples=60, prepare_dense=True).prepare(
        pair[0]).vertex_features is None
    with pytest.raises(ConfigError, match="dense_descriptors"):
        ShapeMatcher(dense_descriptors="hks")


@pytest.mark.parametrize(
    "ours, theirs, expected",
    [
        ((0.911, 0.89), (0.911, 0.87), (False, False)),  # FAUST_r 005 -> 015: a tie, kept
        ((0.942, 0.858), (0.924, 0.907), (False, False)),  # turned round, better oriented
        ((0.539, 0.733), (0.712, 0.812), (True, True)),  # cat1 -> cat6: curvature decides
        ((0.601, 0.660), (0.660, 0.865), (True, False)),  # cat3 -> cat7: orientation decides
        ((0.660, 0.660), (0.601, 0.865), (False, False)),  # orientation alone never does
    ],
)
def test_runner_up_rule(ours, theirs, expected):
    from unispec_torch.matching.matcher import prefer_runner_up

    def quality(agreement, orientation):
        return MatchQuality(math.nan, 2, agreement, orientation, 1.0)

    assert prefer_runner_up(quality(*ours), quality(*theirs), MatcherConfig()) == expected


def _real_pair(folder, source, target, preset):
    """A collection pair matched with ``preset``, and the mean error / sqrt(area) of a dense
    map on every 5th ground-truth point: ``(result, error(point_map) -> float)``."""
    from unispec_torch.data.collection import ShapeCollection
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.mesh import GeodesicSolver
    from unispec_torch.metrics import dense_point_predictions, template_point_errors

    pair = ShapeCollection(folder, pairs=[(source, target)])[0]
    matcher = ShapeMatcher(preset)
    result = matcher.match(matcher.prepare(pair.source_path), matcher.prepare(pair.target_path))
    points = np.arange(0, pair.num_points, 5)
    to_s = result.source_mesh.from_input(pair.gt_source[points])
    to_t = result.target_mesh.from_input(pair.gt_target[points])
    solver = GeodesicSolver(result.target_mesh)

    def error(point_map):
        return template_point_errors(solver, dense_point_predictions(to_s, point_map), to_t).mean

    return result, error


@pytest.mark.slow
def test_learned_features_sharpen_a_real_faust_r_dense_map(shared_data):
    """FAUST_r validation pair tr_reg_070 -> 071 (person 7, never trained on): the learned
    preset's dense map with the features in the final search beats the same match's
    spectral-only dense map (measured 0.0111 against 0.0126 on every 5th point)."""
    from unispec_torch.dense import dense_from_match, dense_map_doubts

    result, error = _real_pair(shared_data / "faust_r", "tr_reg_070", "tr_reg_071", "learned")
    dense = dense_from_match(result)
    fused = error(dense)
    spectral = error(dense_from_match(result, descriptors=None))
    assert fused < 0.016 and fused < spectral, (fused, spectral)
    # the doubts on a real pair: the good map stays near its samples (FAUST_r 206 pairs:
    # 0.575-0.821 spacings), a map sent the wrong way along the vertex order does not
    stray, reasons = dense_map_doubts(result, dense)
    assert 0.4 < stray < result.config.doubt_dense_stray and reasons == [], stray
    assert not result.doubtful, result.quality.reasons
    stray, reasons = dense_map_doubts(result, dense[::-1].copy())
    assert stray > result.config.doubt_dense_stray and reasons, stray


@pytest.mark.slow
def test_learned_features_sharpen_a_real_tosca_r_cat_map(shared_data):
    """TOSCA_r cat10 -> cat3 (an animal: the features were trained on people): the default's
    dense map, which searches the learned features beside the spectral coordinates, beats
    the same match's spectral-only dense map (4.21 -> 3.24 x100 in the collection run,
    docs/results.md, "Learned features in the default dense step")."""
    from unispec_torch.dense import dense_from_match

    result, error = _real_pair(shared_data / "tosca_r", "cat10", "cat3", "default")
    assert result.source.hks.shape[1] == 16  # the sample-level stages keep the HKS
    fused = error(dense_from_match(result))
    spectral = error(dense_from_match(result, descriptors=None))
    assert fused < 0.036 and fused < 0.9 * spectral, (fused, spectral)
