"""The published OpenAPI schema, made to say what the server accepts.

FastAPI derives the schema from the pydantic models, which cannot know the registries or the server's caps,
nor the rules that span several fields. :func:`published_schema` adds them, so that a request valid by the
schema is one the server accepts (and schema-driven clients and fuzzers such as schemathesis agree):

* an optional query or header parameter is absent or a value, never ``null`` (a header cannot carry a JSON
  ``null``; ``Last-Event-ID: null`` is not an event id), so its ``null`` branch is dropped;
* ``tuner``, ``trajectory`` and a job's ``scenario.name`` are enums of the names this server knows, and each
  tuner's ``options`` are limited to the options it declares (``GET /v1/tuners``); ``budget`` is capped at the server's
  ``max_budget``;
* a job gives exactly one of ``trajectory`` and ``waypoints``; an evaluation at most one of ``params`` and
  ``vector`` and at most one of ``trajectory`` and ``waypoints`` (``null`` counts as not given, as on the
  server);
* ``params`` of ``/v1/evaluate`` are the 28 parameter names with their bounds (integers for ``Nc``, ``Np``);
  a job's ``init`` is ``"default"``, all 28 of them, or a normalized vector, and only for the tuners that take
  a warm start (the option ``x0``), never together with ``options.x0``.

What stays outside the schema, checked by the server with a 422 naming the field: the values of a tuner's
options (its constructor validates them), ``Nc <= Np`` (after merging with the defaults; in ``init`` too), and
the shape of waypoints beyond counts and ranges (a spline through them must exist).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from quadmpc_env import trajectories
from quadmpc_env.params import INTEGER_PARAMS, PARAM_NAMES, bounds_table
from tuners.registry import available, get_tuner_class, tuner_options
from tuners.service.config import ServiceConfig
from tuners.service.schemas import MAX_SEED


def _non_null(schema: dict[str, Any]) -> dict[str, Any]:
    """``schema`` without the ``null`` branch of an ``anyOf`` (and without a ``null`` default)."""
    branches = schema.get("anyOf")
    if not isinstance(branches, list):
        return schema
    rest = [b for b in branches if b != {"type": "null"}]
    if len(rest) == len(branches):
        return schema
    out = {k: v for k, v in schema.items() if k != "anyOf"}
    if len(rest) == 1:
        out.update(rest[0])
    else:
        out["anyOf"] = rest
    if out.get("default", 0) is None:
        del out["default"]
    return out


def _string_branch(prop: dict[str, Any]) -> dict[str, Any]:
    """The string schema of a ``str`` or ``str | None`` property (for adding an enum)."""
    for branch in prop.get("anyOf", [prop]):
        if branch.get("type") == "string":
            return dict(branch)
    raise KeyError("no string branch")


def _set_string(prop: dict[str, Any], branch: dict[str, Any]) -> dict[str, Any]:
    if "anyOf" not in prop:
        return {**prop, **branch}
    return {**prop, "anyOf": [branch if b.get("type") == "string" else b for b in prop["anyOf"]]}


def _given(name: str, type_: str) -> dict[str, Any]:
    """Schema of "``name`` is present and not null"."""
    return {"required": [name], "properties": {name: {"type": type_}}}


def _tuner_option_rules(names: list[str]) -> list[dict[str, Any]]:
    rules = []
    for name in names:
        try:
            options = sorted(tuner_options(get_tuner_class(name)))
        except Exception:  # an outside entry point that fails to load: no rule (the server refuses it anyway)
            continue
        rules.append(
            {
                "if": {"required": ["tuner"], "properties": {"tuner": {"const": name}}},
                "then": {"properties": {"options": {"propertyNames": {"enum": options}}}},
            }
        )
    return rules


def _init_schema(generated: dict[str, Any]) -> dict[str, Any]:
    """``init``: the word, all 28 parameters by name with their bounds, a normalized vector, or null."""
    branches = [b for b in generated.get("anyOf", []) if b != {"type": "null"}]
    flat = [sub for b in branches for sub in b.get("oneOf", [b])]
    vector = next(b for b in flat if b.get("type") == "array")
    return {
        "description": (
            'A warm start in the first generation: "default" (the hand-tuned parameters), the 28 parameters by name '
            "(physical values, a parameter file), or a normalized vector of 28 numbers in [-1, 1]; recorded as the "
            "tuner option x0"
        ),
        "anyOf": [
            {"type": "string", "enum": ["default"]},
            {**_params_schema(), "required": list(PARAM_NAMES)},
            vector,
            {"type": "null"},
        ],
        "default": None,
    }


def _warm_start_rules(names: list[str]) -> list[dict[str, Any]]:
    """No ``init`` for a tuner without the option ``x0``; never both ``init`` and ``options.x0``."""
    rules: list[dict[str, Any]] = []
    for name in names:
        try:
            takes = "x0" in tuner_options(get_tuner_class(name))
        except Exception:  # an outside entry point that fails to load (the server refuses it anyway)
            continue
        if not takes:
            rules.append(
                {
                    "if": {"required": ["tuner"], "properties": {"tuner": {"const": name}}},
                    "then": {"properties": {"init": {"type": "null"}}},
                }
            )
    given = {"not": {"type": "null"}}
    both = {
        "required": ["init", "options"],
        "properties": {"init": given, "options": {"required": ["x0"], "properties": {"x0": given}}},
    }
    rules.append({"not": both})
    return rules


def _job_create(schema: dict[str, Any], config: ServiceConfig) -> None:
    props = schema["properties"]
    names = available()
    props["init"] = _init_schema(props["init"])
    props["tuner"] = {**props["tuner"], "enum": names}
    traj = _string_branch(props["trajectory"])
    props["trajectory"] = _set_string(props["trajectory"], {**traj, "enum": list(trajectories.names())})
    props["budget"] = {**props["budget"], "maximum": config.max_budget}
    props["seed"] = {**props["seed"], "maximum": MAX_SEED}  # exact: as a float it would round up to 2**63
    schema["oneOf"] = [_given("trajectory", "string"), _given("waypoints", "object")]
    schema["allOf"] = _tuner_option_rules(names) + _warm_start_rules(names)


def _params_schema() -> dict[str, Any]:
    properties: dict[str, Any] = {}
    for b in bounds_table():
        kind = "integer" if b["name"] in INTEGER_PARAMS else "number"
        properties[b["name"]] = {"type": kind, "minimum": b["low"], "maximum": b["high"], "description": b["unit"]}
    return {"type": "object", "properties": properties, "additionalProperties": False}


def _evaluate_request(schema: dict[str, Any]) -> None:
    props = schema["properties"]
    traj = _string_branch(props["trajectory"])
    props["trajectory"] = _set_string(props["trajectory"], {**traj, "enum": list(trajectories.names())})
    props["params"] = {**props["params"], "anyOf": [_params_schema(), {"type": "null"}]}
    schema["allOf"] = [
        {"not": _both("params", "object", "vector", "array")},
        {"not": _both("trajectory", "string", "waypoints", "object")},
    ]


def _both(a: str, type_a: str, b: str, type_b: str) -> dict[str, Any]:
    """Schema of "both ``a`` and ``b`` are present and not null"."""
    return {"required": [a, b], "properties": {a: {"type": type_a}, b: {"type": type_b}}}


def _integral_bounds(node: Any) -> None:
    """Bounds of integer schemas as integers (pydantic writes ``ge=1`` as ``1.0``), everywhere in ``node``."""
    if isinstance(node, dict):
        if node.get("type") == "integer":
            for key in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
                v = node.get(key)
                if isinstance(v, float) and v.is_integer():
                    node[key] = int(v)
        for v in node.values():
            _integral_bounds(v)
    elif isinstance(node, list):
        for v in node:
            _integral_bounds(v)


def published_schema(app: FastAPI, config: ServiceConfig) -> dict[str, Any]:
    """The app's OpenAPI document with the server's rules added (see the module docstring)."""
    doc = get_openapi(
        title=app.title,
        version=app.version,
        openapi_version=app.openapi_version,
        description=app.description,
        routes=app.routes,
    )
    for path in doc.get("paths", {}).values():
        for operation in path.values():
            for param in operation.get("parameters", []):
                if not param.get("required") and "schema" in param:
                    param["schema"] = _non_null(param["schema"])
    _integral_bounds(doc)
    schemas = doc.get("components", {}).get("schemas", {})
    if "JobCreate" in schemas:
        _job_create(schemas["JobCreate"], config)
    if "EvaluateRequest" in schemas:
        _evaluate_request(schemas["EvaluateRequest"])
    if "ScenarioBody" in schemas:  # the named scenarios this server knows
        from quadmpc_env.scenarios import NAMES as SCENARIOS

        name = schemas["ScenarioBody"]["properties"]["name"]
        schemas["ScenarioBody"]["properties"]["name"] = {**name, "enum": list(SCENARIOS)}
    return doc


def install(app: FastAPI, config: ServiceConfig) -> None:
    """Serve :func:`published_schema` (built on the first request for it, then kept) as the app's schema."""
    cache: list[dict[str, Any]] = []

    def openapi() -> dict[str, Any]:
        if not cache:
            cache.append(published_schema(app, config))
        return cache[0]

    app.openapi = openapi  # type: ignore[method-assign]


__all__ = ["install", "published_schema"]
