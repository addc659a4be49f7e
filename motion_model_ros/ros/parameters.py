"""
The node's parameter services, guarded: undeclared names and malformed requests are refused.

:class:`GuardedParameterServices` is mixed into the node: it replaces the callbacks of rclpy's
``set_parameters`` and ``set_parameters_atomically`` services so that

* a parameter named ``''`` or any other undeclared name is refused with a reason (rclpy alone
  lets an empty name through and creates it), in an atomic request the whole request;
* a request with an unknown type code is refused (rclpy would raise inside the executor and
  stop the node) and reported as ``invalid_parameter_request``;
* an integer for a float parameter is taken as that float (as in a parameter file).

:func:`descriptor` turns the parameter table's specs (:mod:`motion_model_ros.params`) into
rclpy descriptors.
"""

from typing import Any, List, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from .. import params


def descriptor(spec: params.ParameterSpec) -> ParameterDescriptor:
    """Return the rclpy descriptor of ``spec``: description, read-only, range or choices."""
    descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices:
        descriptor.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.kind is float and spec.low is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    elif spec.kind is int and spec.low is not None:
        descriptor.integer_range = [IntegerRange(
            from_value=int(spec.low), to_value=int(spec.high), step=0)]
    return descriptor


class GuardedParameterServices:
    """
    Mixin of an rclpy ``Node``: the guarded parameter services (see the module).

    Call :meth:`_guard_parameter_services` once after ``Node.__init__`` and register
    :meth:`_coerce_parameters` as a pre-set callback; :meth:`_warn` reports a malformed request.
    """

    def _warn(self, kind: str, detail: str) -> None:
        raise NotImplementedError

    def _guard_parameter_services(self) -> None:
        # rclpy's parameter services convert requests with Parameter.from_parameter_msg, which
        # raises on an unknown type code: one malformed request from any peer would leave the
        # executor with the exception and stop the node. They also let a parameter named ''
        # through undeclared. Same behaviour otherwise.
        handlers = {SetParameters: self._on_set_parameters,
                    SetParametersAtomically: self._on_set_parameters_atomically}
        for service in self.services:  # rclpy's: named '<node name>/set_parameters...'
            if service.srv_type in handlers:
                service.callback = handlers[service.srv_type]

    def _parameters_of(self, messages: Sequence[Any]) -> List[Parameter]:
        undeclared = [message.name for message in messages
                      if not message.name or not self.has_parameter(message.name)]
        if undeclared:
            raise ValueError(
                'parameter not declared: ' + ', '.join(repr(name) for name in undeclared)
                + ' (the node declares all of its parameters; an empty name is never one); '
                'nothing was set')
        try:
            return [Parameter.from_parameter_msg(message) for message in messages]
        except (ValueError, TypeError) as error:
            self._warn('invalid_parameter_request', str(error))
            raise

    def _on_set_parameters(self, request: SetParameters.Request,
                           response: SetParameters.Response) -> SetParameters.Response:
        for message in request.parameters:  # one by one, as rclpy's own service does
            try:
                result = self.set_parameters_atomically(self._parameters_of([message]))
            except (ParameterException, ValueError, TypeError) as error:
                result = SetParametersResult(successful=False, reason=str(error))
            response.results.append(result)
        return response

    def _on_set_parameters_atomically(
            self, request: SetParametersAtomically.Request,
            response: SetParametersAtomically.Response) -> SetParametersAtomically.Response:
        try:  # all or nothing: one undeclared or malformed entry refuses the whole request
            response.result = self.set_parameters_atomically(
                self._parameters_of(request.parameters))
        except (ParameterException, ValueError, TypeError) as error:
            response.result = SetParametersResult(successful=False, reason=str(error))
        return response

    def _coerce_parameters(self, parameters: List[Parameter]) -> List[Parameter]:
        coerced = []
        for parameter in parameters:
            spec = params.PARAMETER_SPECS.get(parameter.name)
            if (spec is not None and spec.kind is float
                    and parameter.type_ == Parameter.Type.INTEGER):
                parameter = Parameter(parameter.name, value=float(parameter.value))
            coerced.append(parameter)
        return coerced
