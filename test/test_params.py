"""The one parameter table, reader and writer: a written file reads back and the node takes it."""

import math

import pytest

from motion_model_ros import params


def test_written_file_reads_back_to_the_same_values(tmp_path):
    values = {'model': 'velocity', 'velocity.alpha1': 0.25, 'velocity.alpha6': 1e-5,
              'update_rate': 20, 'odometry.fold_reverse': False, 'num_particles': 500,
              'global_frame_id': 'map', 'velocity.source': 'odom'}
    path = params.write_parameter_file(tmp_path / 'fit.yaml', values,
                                       comments=['fitted by a test', 'second line'])
    text = path.read_text()
    assert text.startswith('# fitted by a test\n# second line\n/**:\n  ros__parameters:\n')
    sections = params.read_parameter_file(path)
    assert [name for name, _ in sections] == ['/**']
    read = params.parameters_for_node(sections)
    assert read == {**values, 'update_rate': 20.0}
    assert type(read['update_rate']) is float and type(read['num_particles']) is int
    params.config_from_parameters(read)  # the node accepts it


def test_writer_refuses_what_the_node_refuses(tmp_path):
    with pytest.raises(params.ParameterError, match='not parameters of the node: alpha9'):
        params.parameter_file_text({'alpha9': 1.0})
    with pytest.raises(params.ParameterError, match=r'must be in \[0.0, 1000.0\]'):
        params.parameter_file_text({'odometry.alpha1': params.ALPHA_MAX * 2})
    with pytest.raises(params.ParameterError, match='must be finite'):
        params.parameter_file_text({'odometry.alpha1': math.nan})
    path = tmp_path / 'kept.yaml'
    path.write_text('mine')
    with pytest.raises(params.ParameterError, match=r'already exists \(use --overwrite\)'):
        params.write_parameter_file(path, {'model': 'odometry'})
    assert path.read_text() == 'mine'
    params.write_parameter_file(path, {'model': 'odometry'}, node_name='motion_model',
                                overwrite=True)
    assert params.parameters_for_node(params.read_parameter_file(path)) == {
        'model': 'odometry'}
    assert [p.name for p in tmp_path.iterdir()] == ['kept.yaml']


def test_the_largest_alpha_is_accepted():
    config = params.config_from_parameters({'odometry.alpha1': params.ALPHA_MAX})
    assert config.odometry_alphas.alpha1 == params.ALPHA_MAX


def test_node_section_overrides_wildcard_whatever_the_order():
    sections = [('/motion_model', {'num_particles': 7}),
                ('/**', {'num_particles': 9, 'model': 'velocity'}),
                ('/other', {'model': 'odometry'})]
    assert params.parameters_for_node(sections) == {'num_particles': 7, 'model': 'velocity'}
    assert params.parameters_for_node(sections, '/ns/motion_model') == {
        'num_particles': 9, 'model': 'velocity'}


def test_student_t_parameters_read_back_and_validate(tmp_path):
    values = {'model': 'odometry', 'noise.distribution': 'student_t',
              'noise.student_t_dof': 3.5, 'odometry.alpha1': 0.1}
    path = params.write_parameter_file(tmp_path / 't.yaml', values)
    read = params.parameters_for_node(params.read_parameter_file(path))
    assert read == values
    assert params.config_from_parameters(read).distribution == 'student_t:3.5'
    assert params.config_from_parameters({'noise.student_t_dof': 3.5}).distribution == 'normal'
    low, high = params.STUDENT_T_DOF_RANGE
    for bad in (2.0, low - 1e-9, high * 2, math.inf):
        with pytest.raises(params.ParameterError, match='noise.student_t_dof must be'):
            params.parameter_file_text({'noise.student_t_dof': bad})
    with pytest.raises(params.ParameterError, match='noise.distribution must be one of'):
        params.parameter_file_text({'noise.distribution': 'student_t:4'})
