#define N 4
shader t()
{
    for (int i = 0; i < N; i++) radiance += color(u);
    for (int i = 0; i < int(v); i++) radiance += color(1);
    for (int i = 0; i < 100; i += 0) radiance += color(1);
    for (int i = 0; i < 1000; i++)
        for (int j = 0; j < 1000; j++) radiance += color(1);
}
