function c = rpf_of_tones(ph, f, p, t)
  % Relative peak factor of sum_j sqrt(p_j) cos(2 pi f_j t + ph_j), summed tone by tone.
  y = zeros(numel(t), 1);
  for j = 1:numel(f)
    y = y + sqrt(p(j)) * cos(2*pi*f(j)*t + ph(j));
  end
  c = (max(y) - min(y)) / (2*sqrt(2)*sqrt(mean(y.^2)));
end
