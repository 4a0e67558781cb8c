shader s() { for (int i = 0; i < 3; i++) { c += color((--0.0)); }
    bool keep = true; }
