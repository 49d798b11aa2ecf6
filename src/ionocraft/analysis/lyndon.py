"""Lyndon words: the Lyndon (Hall) basis of a free Lie algebra, and Witt's count.

Every bracket of the generators ``0 .. q-1`` with at most n letters is a
linear combination of the brackets of the Lyndon words of length <= n (each
bracketed by its standard factorization), and none of those is an
antisymmetric duplicate of another.  :mod:`ionocraft.analysis.lie` generates
its brackets from this basis (letter 0 the drift f, letters 1 .. N the input
fields).

>>> [bracket_text(w, ["f", "g1"]) for w, _, _ in lyndon_brackets(2, 3)]
['f', 'g1', '[f, g1]', '[f, [f, g1]]', '[[f, g1], g1]']
>>> lyndon_count(5, 4) == len(lyndon_brackets(5, 4))
True
"""

from __future__ import annotations

from functools import lru_cache

from ..errors import ParameterError

__all__ = ["lyndon_brackets", "lyndon_count", "bracket_text"]


def _lyndon_words(k, n):
    """All Lyndon words over letters 0..k-1 of length <= n (Duval's algorithm), lexicographic."""
    w = [-1]
    while w:
        w[-1] += 1
        yield tuple(w)
        m = len(w)
        while len(w) < n:
            w.append(w[len(w) - m])
        while w and w[-1] == k - 1:
            w.pop()


def lyndon_brackets(n_letters, max_length):
    """The Lyndon basis of the free Lie algebra up to a length, as bracket trees.

    Parameters
    ----------
    n_letters : int
        Number of generators (letters 0 .. n_letters - 1).
    max_length : int
        Largest number of letters (fields) in a bracket, >= 1.  This is the
        bracket depth plus one: the brackets of depth <= D of
        :func:`ionocraft.analysis.lie.accessibility` are ``lyndon_brackets(n_letters, D + 1)``, and
        the depth of a ``word`` is ``len(word) - 1``.

    Returns
    -------
    list of (word, left, right)
        Ordered by length, then lexicographically.  ``word`` is a tuple of
        letters; ``left`` and ``right`` are the words of its standard
        factorization (``None`` for a single letter): the bracket is
        ``[left, right]``.

    Examples
    --------
    >>> [w for w, _, _ in lyndon_brackets(2, 3)]
    [(0,), (1,), (0, 1), (0, 0, 1), (0, 1, 1)]
    >>> len(lyndon_brackets(5, 4))         # f and four thrusters, up to 4 fields = depth 3
    205
    """
    if n_letters < 1 or max_length < 1:
        raise ParameterError(f"n_letters and max_length must be >= 1, got {n_letters!r} and {max_length!r}")
    words = sorted(_lyndon_words(n_letters, max_length), key=lambda w: (len(w), w))
    known = set(words)
    out = []
    for w in words:
        if len(w) == 1:
            out.append((w, None, None))
            continue
        for i in range(1, len(w)):     # the longest proper Lyndon suffix
            if w[i:] in known:
                out.append((w, w[:i], w[i:]))
                break
    return out


def bracket_text(word, names):
    """Readable bracket of a Lyndon word, such as ``[[f, g1], [f, g2]]``.

    Parameters
    ----------
    word : tuple of int
        Letters (indices into `names`).
    names : sequence of str
        Name of each letter.

    Returns
    -------
    str

    Examples
    --------
    >>> bracket_text((0, 1, 0, 2), ["f", "g1", "g2"])
    '[[f, g1], [f, g2]]'
    """
    if len(word) == 1:
        return names[word[0]]
    u, v = _standard_factorization(tuple(word))
    return f"[{bracket_text(u, names)}, {bracket_text(v, names)}]"


@lru_cache(maxsize=4096)
def _standard_factorization(word):
    """``(u, v)`` with ``v`` the longest proper suffix of the Lyndon word `word` that is a Lyndon word.

    The split :func:`lyndon_brackets` makes.  A word is a Lyndon word iff it is
    smaller than each of its proper suffixes (lexicographically, a prefix before its extensions).

    Raises
    ------
    ParameterError
        If `word` is not a Lyndon word of length >= 2.
    """
    if len(word) >= 2 and all(word < word[k:] for k in range(1, len(word))):
        for i in range(1, len(word)):
            suffix = word[i:]
            if all(suffix < suffix[k:] for k in range(1, len(suffix))):
                return word[:i], suffix
    raise ParameterError(f"{word!r} is not a Lyndon word of two or more letters")


def lyndon_count(n_letters, max_length):
    """Number of Lyndon words on `n_letters` letters of length 1 .. `max_length` (Witt's formula).

    The number of brackets :func:`lyndon_brackets` generates, counted
    without generating them: ``sum_n (1/n) sum_{d | n} mu(d) q^(n/d)``.

    Parameters
    ----------
    n_letters : int
        Number of generators q (the drift and the N input fields: N + 1).
    max_length : int
        Largest word length (bracket depth + 1).

    Returns
    -------
    int

    >>> lyndon_count(5, 4), lyndon_count(5, 5)      # 4 thrusters: depth 3, depth 4
    (205, 829)
    """
    def mobius(n):
        result, p, m = 1, 2, n
        while p * p <= m:
            if m % p == 0:
                m //= p
                if m % p == 0:
                    return 0
                result = -result
            p += 1
        return -result if m > 1 else result

    q = int(n_letters)
    return sum(sum(mobius(d) * q ** (n // d) for d in range(1, n + 1) if n % d == 0) // n
               for n in range(1, int(max_length) + 1))
