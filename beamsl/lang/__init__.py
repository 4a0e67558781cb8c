"""The language: preprocess, lex, parse, the typed AST, the checker; the tables of shader
kinds, operators and builtins with their float64 meaning; folding and the interpreter."""
