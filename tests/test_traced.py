"""Functions traced once per process (:mod:`wr2l_jax.traced`): one trace across call sites, vmaps and programs, the
same numbers as the function itself, and no trace shared across x64 settings."""

import jax
import jax.numpy as jnp
import numpy as np

from wr2l_jax.traced import traced_once


class _Owner:
    pass


def _counting(calls):
    def body(a, b):
        calls.append(1)
        return jnp.sin(a) * b + jnp.cos(b)

    return body


def test_one_trace_serves_every_call_site_vmap_and_program():
    calls = []
    owner = _Owner()
    body = _counting(calls)

    def program(a, b):
        f = traced_once(owner, "body", body)
        once = f(a, b)
        looped = jax.lax.fori_loop(0, 3, lambda _, v: traced_once(owner, "body", body)(v, b), a)
        batched = jax.vmap(lambda v: traced_once(owner, "body", body)(v, b))(jnp.stack([a, a + 1.0]))
        return once, looped, batched

    a, b = jnp.linspace(0.0, 1.0, 4), jnp.full(4, 0.5)
    got = jax.jit(program)(a, b)
    jax.jit(lambda a, b: program(a, b)[0] * 2.0)(a, b)  # another program, same signature
    assert len(calls) == 1

    expect = _counting([])
    looped = a
    for _ in range(3):
        looped = expect(looped, b)
    np.testing.assert_allclose(got[0], expect(a, b), rtol=1e-6)
    np.testing.assert_allclose(got[1], looped, rtol=1e-6)
    np.testing.assert_allclose(got[2], jnp.stack([expect(a, b), expect(a + 1.0, b)]), rtol=1e-6)


def test_the_name_is_the_lowered_function_and_owners_do_not_share():
    calls = []
    first, second = _Owner(), _Owner()
    f = traced_once(first, "shared_name", _counting(calls))
    assert traced_once(first, "shared_name", _counting(calls)) is f  # the first function is kept under its name
    assert traced_once(second, "shared_name", _counting(calls)) is not f
    assert "@shared_name(" in jax.jit(f).lower(jnp.ones(2), jnp.ones(2)).as_text()


def test_x64_settings_get_their_own_trace():
    owner = _Owner()

    def scale(a):
        return a * jnp.asarray(0.1)  # the constant's dtype follows the x64 setting at trace time

    x32 = traced_once(owner, "scale", scale)
    assert x32(jnp.ones(2)).dtype == jnp.float32
    with jax.enable_x64(True):
        x64 = traced_once(owner, "scale", scale)
        assert x64 is not x32
        out = x64(jnp.ones(2, jnp.float64))
        assert out.dtype == jnp.float64
        np.testing.assert_array_equal(np.asarray(out), np.full(2, 0.1))
    assert traced_once(owner, "scale", scale) is x32
