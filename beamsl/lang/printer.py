"""Readable text of the typed AST (``beamslc compile --emit ast|ir|opt-ir``)."""
from __future__ import annotations

from . import ast as A
from .ops import BINARY



def expr_text(e: A.Expr, typed: bool = False) -> str:
    """Source-like text of an expression; ``typed`` adds ``:type@rate`` to names."""
    def go(e: A.Expr, prec: int = 0) -> str:
        if isinstance(e, A.Literal):
            v = e.value
            if isinstance(v, tuple):
                return f"{e.type}({', '.join(_num(x) for x in v)})"
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, str):
                return '"' + v.replace('"', '\\"') + '"'
            text = _num(v) if isinstance(v, float) else str(v)
            # a folded negative constant: "-x" must not meet another sign ("--" is a token)
            return f"({text})" if text.startswith("-") and prec else text
        if isinstance(e, A.Name):
            if typed and e.ref is not None:
                if e.ref.kind in ("local", "outparam", "output"):  # rates of locals: opt-IR
                    return f"{e.ref.name}:{e.type}"
                return f"{e.ref.name}:{e.type}@{e.ref.rate.name.lower()}"
            return e.id
        if isinstance(e, A.Unary):
            inner = go(e.operand, 7)
            if inner[:1] in ("-", "+"):  # "--" and "++" are tokens of their own
                inner = f"({inner})"
            s = f"{e.op}{inner}"
            return f"({s})" if prec > 7 else s  # -x ^ 2 is -(x ^ 2)
        if isinstance(e, A.Binary):
            op = BINARY[e.op]
            p, right_assoc = op.precedence, op.right_assoc
            s = (f"{go(e.left, p + right_assoc)} {e.op} "
                 f"{go(e.right, p + (not right_assoc))}")
            return f"({s})" if p < prec else s
        if isinstance(e, A.Ternary):
            s = f"{go(e.cond, 1)} ? {go(e.then)} : {go(e.other)}"
            return f"({s})" if prec else s
        if isinstance(e, A.Construct):
            return f"{e.target}({', '.join(go(a) for a in e.args)})"
        if isinstance(e, A.Member):
            return f"{go(e.obj, 9)}.{e.field}"
        if isinstance(e, A.Index):
            return f"{go(e.obj, 9)}[{go(e.index_expr)}]"
        if isinstance(e, A.Call):
            return f"{e.name}({', '.join(go(a) for a in e.args)})"
        return f"<{type(e).__name__}>"
    return go(e)


def _num(x: float) -> str:
    s = repr(float(x))
    return s if ("." in s or "e" in s or "n" in s) else s + ".0"


def stmt_lines(st: A.Stmt, indent: int = 0, typed: bool = False) -> list[str]:
    pad = "    " * indent
    t = lambda e: expr_text(e, typed)  # noqa: E731
    if isinstance(st, A.VarDecl):
        init = f" = {t(st.init)}" if st.init is not None else ""
        return [f"{pad}{st.type_name} {st.name}{init};"]
    if isinstance(st, A.Assign):
        return [f"{pad}{t(st.target)} {st.op} {t(st.value)};"]
    if isinstance(st, A.ExprStmt):
        return [f"{pad}{t(st.expr)};"]
    if isinstance(st, A.Block):
        out = [f"{pad}{{"]
        for s in st.body:
            out += stmt_lines(s, indent + 1, typed)
        return out + [f"{pad}}}"]
    if isinstance(st, A.If):
        out = [f"{pad}if ({t(st.cond)})"] + stmt_lines(_blk(st.then), indent, typed)
        if st.other is not None:
            out += [f"{pad}else"] + stmt_lines(_blk(st.other), indent, typed)
        return out
    if isinstance(st, A.For):
        head = (f"{pad}for ({st.init.type_name} {st.init.name} = {t(st.init.init)}; "
                f"{t(st.cond)}; {t(st.step.target)} {st.step.op} {t(st.step.value)})"
                f"  // {st.trip_count} iterations")
        return [head] + stmt_lines(_blk(st.body), indent, typed)
    if isinstance(st, A.Return):
        return [f"{pad}return{(' ' + t(st.value)) if st.value is not None else ''};"]
    return [f"{pad}<{type(st).__name__}>"]


def _blk(st: A.Stmt) -> A.Block:
    return st if isinstance(st, A.Block) else A.Block([st])


def program_text(program: A.Program, typed: bool = False) -> str:
    """The whole program (functions actually used, consts, the shader)."""
    out: list[str] = []
    for it in program.items:
        if isinstance(it, A.ConstDecl):
            out.append(f"const {it.type_name} {it.name} = {expr_text(it.value_expr, typed)};")
        elif isinstance(it, A.FunctionDecl):
            if typed and not it.used:
                continue
            params = ", ".join(("output " if p.is_output else "") + f"{p.type_name} {p.name}"
                               for p in it.params)
            out.append(f"{it.ret_type_name} {it.name}({params})")
            out += stmt_lines(it.body, 0, typed)
        elif isinstance(it, A.ShaderDecl):
            params = []
            for p in it.params:
                meta = ""
                if p.metadata:
                    meta = " [[ " + ", ".join(
                        f"{m.type_name + ' ' if m.type_name else ''}{m.name}"
                        + (f" = {m.value!r}" if m.value_expr is not None else "")
                        for m in p.metadata) + " ]]"
                params.append(f"    {'attribute ' if p.is_attribute else ''}{p.type_name} "
                              f"{p.name} = {expr_text(p.default, typed)}{meta}")
            out.append(f"{it.kind} {it.name}(\n" + ",\n".join(params) + ")")
            out += stmt_lines(it.body, 0, typed)
    return "\n".join(out) + "\n"


def body_text(body: A.Block, typed: bool = True) -> str:
    return "\n".join(stmt_lines(body, 0, typed)) + "\n"
