"""The figures' noise: node parameter files in config/, following the book's settings."""

import pytest
import yaml

from motion_model_ros import figures, params

from .common import CONFIG, MODEL_SETTINGS


@pytest.mark.parametrize('path', sorted(CONFIG.glob('figure_*.yaml')), ids=lambda p: p.name)
def test_parameter_files_are_node_parameter_files(path):
    """``/**: ros__parameters:`` with ``model`` and ``<model>: alpha1..`` as float parameters."""
    document = yaml.safe_load(path.read_text())
    assert list(document) == ['/**']
    parameters = document['/**']['ros__parameters']
    model = parameters['model']
    assert model in figures.MODEL_FIGURES
    count = figures.ALPHA_COUNTS[model]
    alphas = parameters[model]
    assert sorted(alphas) == [f'alpha{i}' for i in range(1, count + 1)]
    # a double parameter rejects an integer literal: every alpha must be written as a float
    assert all(isinstance(value, float) and value >= 0.0 for value in alphas.values())
    noise = figures.load_figure_noise(path.stem[len('figure_'):], CONFIG)
    assert noise.model == model
    assert noise.alphas.as_tuple() == tuple(alphas[f'alpha{i}'] for i in range(1, count + 1))


def test_every_figure_has_its_parameter_file():
    """The model figures' settings a, b, c, the path and the bag figure: one file each."""
    names = {p.stem for p in CONFIG.glob('figure_*.yaml')}
    assert names == {f'figure_{m}_{s}' for m, s in MODEL_SETTINGS} | {'figure_path',
                                                                      'figure_bag'}


def test_settings_follow_the_book():
    """(b): small angular, large translational error; (c): the opposite (vs. the moderate a)."""
    def alphas(name):
        return figures.load_figure_noise(name, CONFIG).alphas

    a, b, c = (alphas(f'velocity_{s}') for s in 'abc')
    assert b.alpha1 > a.alpha1 and b.alpha2 > a.alpha2  # translational (v) error
    assert b.alpha3 < a.alpha3 and b.alpha4 < a.alpha4  # angular (omega) error
    assert c.alpha1 < a.alpha1 and c.alpha3 > a.alpha3 and c.alpha4 > a.alpha4
    a, b, c = (alphas(f'odometry_{s}') for s in 'abc')
    assert b.alpha3 > a.alpha3 and b.alpha1 < a.alpha1  # translation noise up, rotation down
    assert c.alpha1 > a.alpha1 and c.alpha2 > a.alpha2 and c.alpha3 < a.alpha3
    a, b, c = (alphas(f'omni_{s}') for s in 'abc')  # as the odometry model's, strafe too
    assert b.alpha3 > a.alpha3 and b.alpha5 > a.alpha5 and b.alpha1 < a.alpha1
    assert c.alpha1 > a.alpha1 and c.alpha2 > a.alpha2 and c.alpha3 < a.alpha3
    assert c.alpha5 < a.alpha5


def test_the_node_reads_the_same_noise():
    """The node's own parameter reading turns each figure file into the figure's alphas."""
    for path in sorted(CONFIG.glob('figure_*.yaml')):
        noise = figures.load_figure_noise(path.stem[len('figure_'):], CONFIG)
        config = params.config_from_parameters(
            params.parameters_for_node(params.read_parameter_file(path)))
        assert config.model == noise.model
        assert config.sampler_alphas == noise.alphas, path.name


def test_figure_files_are_read_as_the_node_reads_them(tmp_path):
    """Dotted and nested names, rcl's precedence (the node's section over /**), checks."""
    (tmp_path / 'figure_x.yaml').write_text(
        '/**:\n  ros__parameters:\n    model: odometry\n    odometry.alpha1: 0.1\n'
        '    odometry:\n      alpha2: 0.2\n      alpha3: 0.3\n      alpha4: 0.4\n'
        'motion_model:\n  ros__parameters:\n    odometry.alpha4: 0.04\n')
    noise = figures.load_figure_noise('x', tmp_path)
    assert noise.model == 'odometry'
    assert noise.alphas.as_tuple() == (0.1, 0.2, 0.3, 0.04)
    (tmp_path / 'figure_y.yaml').write_text(
        '/**:\n  ros__parameters:\n    model: odometry\n'
        '    odometry: {alpha1: 0.1, alpha2: 0.2, alpha3: 0.3, alpha4: 5.0e3}\n')
    with pytest.raises(figures.FiguresError, match=r'odometry\.alpha4 must be in'):
        figures.load_figure_noise('y', tmp_path)
    (tmp_path / 'figure_z.yaml').write_text('/**:\n  parameters: {}\n')
    with pytest.raises(figures.FiguresError, match="parameter 'model' must be"):
        figures.load_figure_noise('z', tmp_path)
