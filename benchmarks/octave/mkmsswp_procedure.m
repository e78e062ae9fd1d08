function vals = mkmsswp_procedure(T)
  % The reference for tests/design/test_multisine.py: SIDPAC mkmsswp's procedure (8 inputs,
  % 100 Hz, fmax 12 Hz, fmin 2/T, flat power 1/max(M), Schroeder start, up to 50 rounds of
  % fminsearch with default options, each followed by a shift to the next zero crossing in
  % 1e-4 s steps) on this Octave's own fminsearch. Prints each input's RPF on t = 0:dt:T.
  % Run from this folder: octave --eval "mkmsswp_procedure(1.5);"
  dt = 0.01; m = 8; t = (0:dt:T)';
  fmin = fix(max(0, 2/T)/(1/T))*(1/T); fmax = ceil(min(12, 1/(2*dt))/(1/T))*(1/T);
  fo = (fmin:1/T:fmax)'; nf = numel(fo);
  M = zeros(m, 1);
  for j = 1:m
    M(j) = numel(fo(j:m:nf));
  end
  vals = zeros(m, 1);
  for j = 1:m
    f = sort(fo(j:m:nf)); w = 2*pi*f; p = ones(M(j), 1) / max(M);
    ph = zeros(M(j), 1);
    for n = 2:M(j)
      ph(n) = ph(n-1) - 2*pi*(f(n) - f(n-1))*T*sum(p(1:n-1));
    end
    pf = rpf_of_tones(ph, f, p, t);
    for k = 1:50
      if pf > 1.01
        ph = fminsearch(@(x) rpf_of_tones(x, f, p, t), ph);
        off = zeros(M(j), 1);
        s0 = sign(sum(sqrt(p).*cos(ph)));
        while sign(sum(sqrt(p).*cos(ph + off))) == s0
          off = off + 1e-4*w;
        end
        ph = ph + off;
        pf = rpf_of_tones(ph, f, p, t);
      end
    end
    vals(j) = rpf_of_tones(ph, f, p, t);
    printf("T %g input %d tones %d RPF %.6f\n", T, j, M(j), vals(j));
  end
  printf("T %g worst %.4f median %.4f\n", T, max(vals), median(vals));
end
